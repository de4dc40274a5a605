"""The documentation against the code: README.md and docs/guides/ (issue #35, item 7).

* the generated configuration page is current (``docs/make_config_tables.py``);
* every `lwmnav …` command line the docs show names a real subcommand and only its flags,
  checked through ``lwmnav.cli.build_parser()`` (no subprocess; values are not checked);
* the modules, files and presets the docs name exist;
* README.md stays short and nothing points outside the repository;
* ``docs/make_readme_results.py`` renders the README's results table from a demo summary.
"""

from __future__ import annotations

import argparse
import ast
import importlib.util
import json
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
GUIDES = ROOT / "docs" / "guides"
CONFIG_PAGE = GUIDES / "configuration.md"
MAX_README_LINES = 300


def load_script(name: str):
    path = ROOT / "docs" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"docs_{name}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def doc_files() -> list[Path]:
    return [README, *sorted(GUIDES.glob("*.md"))]


def hand_written() -> list[Path]:
    return [p for p in doc_files() if p != CONFIG_PAGE]


@pytest.fixture(scope="module")
def parser():
    from lwmnav.cli import build_parser

    return build_parser()


# ---------------------------------------------------------------------------------------
# The generated configuration page


def test_configuration_page_is_current():
    page = load_script("make_config_tables").render()
    assert CONFIG_PAGE.is_file(), "docs/guides/configuration.md is missing: run python docs/make_config_tables.py"
    assert CONFIG_PAGE.read_text(encoding="utf-8") == page, "docs/guides/configuration.md is stale: run python docs/make_config_tables.py"


def test_configuration_page_has_every_config_command(parser):
    tables = load_script("make_config_tables")
    commands = [line for line, _, _ in tables.config_commands(parser)]
    assert {"lwmnav train wm", "lwmnav eval nav", "lwmnav data convert rosbag", "lwmnav calibrate arrival", "lwmnav demo"} <= set(commands)
    assert "lwmnav data check" not in commands  # argparse flags of its own, no config dataclass
    text = CONFIG_PAGE.read_text(encoding="utf-8")
    for line in commands:
        assert f"## `{line}`" in text
    # a nested section's own default, not the nested class's: train grpo's learning rate
    grpo = text.split("## `lwmnav train grpo`")[1].split("\n## ")[0]
    assert "| `--train.lr` | float | `1e-05` |" in grpo


# ---------------------------------------------------------------------------------------
# Command lines shown in the docs

#: an upper-case word stands for any value (RUN_DIR) or any command (COMMAND), as does an ellipsis
PLACEHOLDER = re.compile(r"[A-Z][A-Z0-9_]*|…|\.\.\.")
FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.S | re.M)
INLINE = re.compile(r"(?<!`)`([^`\n]+)`(?!`)")


def command_lines(text: str, inline: bool) -> list[str]:
    """`lwmnav …` command lines of a Markdown text: in fenced code blocks (continuation lines
    joined), and with ``inline`` in inline code spans too."""
    found = []
    for block in FENCE.findall(text):
        for line in block.replace("\\\n", "").splitlines():
            line = line.strip().removeprefix("$ ")
            if line.startswith("lwmnav ") or " -m lwmnav.cli " in line:
                found.append(line)
    if inline:
        prose = FENCE.sub("", text)
        found += [span for span in INLINE.findall(prose) if span.startswith("lwmnav ")]
    return found


def command_words(line: str) -> list[str]:
    """The words after `lwmnav` (or `-m lwmnav.cli`), comments dropped."""
    words = shlex.split(line, comments=True)
    if "lwmnav.cli" in words:
        return words[words.index("lwmnav.cli") + 1:]
    return words[1:]


def subcommand(parser: argparse.ArgumentParser, *names: str) -> argparse.ArgumentParser:
    for name in names:
        parser = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
    return parser


def check_command(parser, line: str) -> list[str]:
    """What is wrong with one command line: an unknown (sub)command or a flag the command lacks."""
    from lwmnav.cli import REPORT_COMMANDS

    words = [w for w in command_words(line) if w != "--debug"]  # the CLI takes --debug anywhere
    if len(words) > 1 and words[0] == "report" and words[1] not in REPORT_COMMANDS:
        words.insert(1, "run")  # `lwmnav report RUN_DIR` is `lwmnav report run RUN_DIR`, as lwmnav.cli.main does
    path = ["lwmnav"]
    current = parser
    while True:
        subs = [a for a in current._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs:
            break
        if not words or words[0] in ("-h", "--help") or PLACEHOLDER.fullmatch(words[0]):
            return []  # `lwmnav train --help`, or a placeholder such as `lwmnav COMMAND --help`
        if words[0] not in subs[0].choices:
            return [f"{line!r}: {' '.join(path)} has no subcommand {words[0]!r} (known: {', '.join(subs[0].choices)})"]
        path.append(words[0])
        current = subs[0].choices[words.pop(0)]
    flags = set(current._option_string_actions)
    return [f"{line!r}: {' '.join(path)} has no flag {word.split('=')[0]}"
            for word in words if word.startswith("--") and word.split("=")[0] not in flags]


def documented_commands() -> list[tuple[str, str]]:
    out = []
    for path in doc_files():
        text = path.read_text(encoding="utf-8")
        out += [(str(path.relative_to(ROOT)), line) for line in command_lines(text, inline=path != CONFIG_PAGE)]
    return out


def test_every_documented_command_exists_with_its_flags(parser):
    commands = documented_commands()
    assert len(commands) > 40, "the collector should see the docs' command lines"
    assert any(where == "README.md" for where, _ in commands)
    problems = [f"{where}: {problem}" for where, line in commands for problem in check_command(parser, line)]
    assert problems == []


def test_the_command_checker_sees_mistakes(parser):
    assert check_command(parser, "lwmnav eval nav --navigators oracle --floor x --slide_on_contact true") == []
    assert check_command(parser, "lwmnav report runs/demo --plans 5") == []
    assert check_command(parser, "torchrun --nproc_per_node 2 -m lwmnav.cli train wm --train.max-steps 5  # DDP") == []
    assert check_command(parser, "lwmnav data check DATA/ --no-verify-images") == []
    assert check_command(parser, "lwmnav COMMAND --help") == []
    assert check_command(parser, "lwmnav eval nav --navigatorz oracle") != []
    assert check_command(parser, "lwmnav eval navigate --episodes 3") != []
    assert check_command(parser, "lwmnav data samples --dataset D --train.out x") != []
    text = "```bash\nlwmnav train wm --config X \\\n    --train.out RUN_DIR   # comment --not-a-flag\n```\nand `lwmnav demo --out x`.\n"
    assert command_lines(text, inline=True) == ["lwmnav train wm --config X     --train.out RUN_DIR   # comment --not-a-flag",
                                                "lwmnav demo --out x"]
    assert check_command(parser, command_lines(text, inline=False)[0]) == []


def test_benchmark_guide_lists_every_navigator_spec(parser):
    """Every spec form of ``NAVIGATOR_SPECS`` (src/lwmnav/navigate/specs.py) and of
    `eval nav --help`, with every option, is in docs/guides/benchmark.md."""
    tree = ast.parse((ROOT / "src" / "lwmnav" / "navigate" / "specs.py").read_text(encoding="utf-8"))
    specs = next(ast.literal_eval(node.value) for node in tree.body if isinstance(node, ast.Assign)
                 and any(getattr(t, "id", None) == "NAVIGATOR_SPECS" for t in node.targets))
    eval_nav = subcommand(parser, "eval", "nav")
    listed = eval_nav._option_string_actions["--navigators"].help.split("navigator specs:", 1)[1].split("(NAME=SPEC", 1)[0]
    guide = (GUIDES / "benchmark.md").read_text(encoding="utf-8")
    assert "`NAME=SPEC`" in guide
    for spec in [*specs, *(s.strip() for s in listed.split(", ") if s.strip())]:
        kind = re.match(r"\w+", spec).group()
        assert f"`{kind}" in guide, f"benchmark.md does not list the navigator spec {spec}"
        for option in re.findall(r"(\w+)=", spec):
            assert f"{option}=" in guide, f"benchmark.md does not give the option {option}= of {spec}"


# ---------------------------------------------------------------------------------------
# What the docs name exists

DOTTED = re.compile(r"\blwmnav(?:\.[A-Za-z_][A-Za-z0-9_]*)+")
PATHS = re.compile(r"(?<![\w/.])((?:src/lwmnav|lwmnav|configs|docs|benchmarks|tests)/[\w./{},-]*\w)")


def module_file(parts: list[str]) -> Path | None:
    base = ROOT / "src" / Path(*parts)
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def top_level_names(path: Path) -> set[str]:
    names = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names |= {t.id for t in targets if isinstance(t, ast.Name)}
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names}
    return names


def missing_reference(dotted: str) -> str | None:
    """``lwmnav.a.b.Name[.attr]``: the longest module prefix must exist, and the name after it
    must be defined at the top of that module (a class's attributes are not checked)."""
    parts = dotted.split(".")
    for k in range(len(parts), 0, -1):
        path = module_file(parts[:k])
        if path is None:
            continue
        if k == len(parts) or parts[k] in top_level_names(path) or module_file(parts[: k + 1]):
            return None
        return f"{dotted}: {'.'.join(parts[:k])} defines no {parts[k]}"
    return f"{dotted}: no such module"


def expand(path: str) -> list[str]:
    """`a/{b,c}.py` → a/b.py, a/c.py (the brace lists the docs use)."""
    match = re.search(r"\{([^{}]*)\}", path)
    if not match:
        return [path]
    return [p for option in match.group(1).split(",") for p in expand(path[: match.start()] + option + path[match.end():])]


#: files the docs name before they exist: the demo summary the README's table is made from
NOT_YET = {"docs/results/demo/summary.json"}


def missing_path(ref: str) -> list[str]:
    out = []
    for path in expand(ref):
        if "*" in path or "<" in path or path in NOT_YET:
            continue
        for root in ((ROOT / "src",) if path.startswith("lwmnav/") else (ROOT,)):
            if not (root / path).exists():
                out.append(path)
    return out


def test_modules_files_and_presets_the_docs_name_exist():
    problems = []
    for doc in hand_written():
        text = doc.read_text(encoding="utf-8")
        for dotted in sorted(set(DOTTED.findall(text))):
            if (why := missing_reference(dotted)) is not None:
                problems.append(f"{doc.name}: {why}")
        for ref in sorted(set(PATHS.findall(text))):
            problems += [f"{doc.name}: {p} does not exist" for p in missing_path(ref)]
    assert problems == []


def test_the_reference_checkers_see_mistakes():
    assert missing_reference("lwmnav.navigate.onnx.OnnxNavigator") is None
    assert missing_reference("lwmnav.navigate.reflex.BumperReflex") is None
    assert missing_reference("lwmnav.eval.episode") is not None
    assert missing_reference("lwmnav.navigate.onnx.OnnxNavigatr") is not None
    assert missing_path("src/lwmnav/eval/benchmark.py") == [] and missing_path("configs/rosbag/scand.yaml") == []
    assert missing_path("lwmnav/train/{wm,policy}.py") == [] and missing_path("lwmnav/eval/navigators.py") != []


# ---------------------------------------------------------------------------------------
# README size, and nothing outside the repository


def test_readme_is_short_and_nothing_points_outside_the_repository():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= MAX_README_LINES, f"README.md has {len(lines)} lines; at most {MAX_README_LINES} (move reference text to docs/guides/)"
    for doc in doc_files():
        assert "../shared" not in doc.read_text(encoding="utf-8"), f"{doc.relative_to(ROOT)} points outside the repository"


def test_links_between_the_docs_resolve():
    anchor = load_script("make_config_tables").anchor
    for doc in hand_written():
        for target, fragment in re.findall(r"\]\(([^)#\s]+)(?:#([^)\s]*))?\)", doc.read_text(encoding="utf-8")):
            if "://" in target:
                continue
            path = doc.parent / target
            assert path.exists(), f"{doc.relative_to(ROOT)} links to {target}, which does not exist"
            if fragment and path.suffix == ".md":
                headings = re.findall(r"^#+ (.+)$", path.read_text(encoding="utf-8"), re.M)
                assert fragment in {anchor(h) for h in headings}, f"{doc.relative_to(ROOT)} links to {target}#{fragment}: no such heading"


# ---------------------------------------------------------------------------------------
# The README's results table


def summary_fixture() -> dict:
    bins = [(1.5, 3.0), (3.0, 5.0), (5.0, 10.0)]

    def strata(*srs):
        return [{"min_m": lo, "max_m": hi, "episodes": 0 if sr is None else 4, "sr": sr} for (lo, hi), sr in zip(bins, srs)]

    return {
        "commit": "0000000", "command": "lwmnav demo --out runs/demo --steps-only True", "seed": 0, "wall_time_s": 3000.0,
        "world_model": {"pe": 0.8123, "acc3": 0.565, "oe": 0.5},
        "nav": {
            "floor": "blind + reflex", "episodes": 12,
            "metrics": {
                "oracle": {"sr": 1.0, "spl": 0.98, "stop_precision": 1.0},
                "LWM planner + reflex": {"sr": 0.5, "spl": 0.4123, "stop_precision": 0.75},
                "blind + reflex": {"sr": 0.25, "spl": 0.2, "stop_precision": None},
            },
            "sr_by_length": {
                "oracle": strata(1.0, 1.0, 1.0),
                "LWM planner + reflex": strata(0.75, 0.5, None),
                "blind + reflex": strata(0.5, 0.25, 0.0),
            },
        },
    }


def test_results_table_renders_from_a_summary():
    results = load_script("make_readme_results")
    block = results.render(summary_fixture())
    assert "| navigator | SR (%) | SR / floor | SPL | STOP precision (%) | SR easy 1.5–3 m (%) | SR medium 3–5 m (%) | SR hard 5–10 m (%) |" in block
    assert "| oracle | 100.0 | 4.0× | 0.980 | 100 | 100 | 100 | 100 |" in block
    assert "| LWM planner + reflex | 50.0 | 2.0× | 0.412 | 75 | 75 | 50 | — |" in block
    assert "| blind + reflex | 25.0 | floor | 0.200 | — | 50 | 25 | 0 |" in block
    assert "PE 0.812 m, ACC3 56.5 %" in block and "50.0 min" in block and "lwmnav demo --out runs/demo --steps-only True" in block
    assert "0000000" not in block  # no commit hashes in the README


def test_results_script_rewrites_only_the_block(tmp_path):
    results = load_script("make_readme_results")
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps(summary_fixture()))
    readme = tmp_path / "README.md"
    before, after = "# title\n\n## Results\n\n", "\nmore text\n"
    readme.write_text(f"{before}{results.BEGIN}\nplaceholder\n{results.END}{after}")
    assert results.main(["--summary", str(summary), "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert text.startswith(before + results.BEGIN + "\n") and text.endswith(results.END + after)
    assert "placeholder" not in text and results.render(summary_fixture()) in text
    assert results.main(["--summary", str(summary), "--readme", str(readme)]) == 0
    assert readme.read_text() == text  # twice: the same bytes


def test_results_script_leaves_the_readme_alone_without_a_summary(tmp_path, capsys):
    results = load_script("make_readme_results")
    readme = tmp_path / "README.md"
    readme.write_text(f"{results.BEGIN}\nplaceholder\n{results.END}\n")
    assert results.main(["--summary", str(tmp_path / "missing.json"), "--readme", str(readme)]) != 0
    assert "does not exist yet" in capsys.readouterr().err
    assert readme.read_text() == f"{results.BEGIN}\nplaceholder\n{results.END}\n"
    broken = tmp_path / "README2.md"
    broken.write_text("no markers\n")
    summary = tmp_path / "summary.json"
    summary.write_text(json.dumps(summary_fixture()))
    assert results.main(["--summary", str(summary), "--readme", str(broken)]) != 0
    assert broken.read_text() == "no markers\n"


def test_readme_holds_the_results_markers_once():
    results = load_script("make_readme_results")
    lines = [line.strip() for line in README.read_text(encoding="utf-8").splitlines()]
    assert lines.count(results.BEGIN) == 1 and lines.count(results.END) == 1
    assert lines.index(results.BEGIN) < lines.index(results.END)
    if not results.SUMMARY.is_file():  # until the demo's summary is committed: one line saying where the table comes from
        block = lines[lines.index(results.BEGIN) + 1: lines.index(results.END)]
        assert len(block) == 1 and "docs/make_readme_results.py" in block[0]
