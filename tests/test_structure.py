"""The code's structure (issue #23): what a reader can rely on without reading every file."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "lwmnav"
MAX_LINES = 600
#: a file over MAX_LINES says why in its opening docstring, in a sentence starting so
LENGTH_REASON = "Over 600 lines because"


def python_files(*folders: Path) -> list[Path]:
    return sorted(p for folder in folders for p in folder.rglob("*.py"))


def private_imports(path: Path, root: Path = ROOT) -> list[str]:
    """``from lwmnav.x import _name`` (and ``import lwmnav.x._y``) anywhere in ``path``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in ("lwmnav", "test_policy"):
            found += [f"{path.relative_to(root)}:{node.lineno} from {node.module} import {a.name}"
                      for a in node.names if a.name.startswith("_")]
        modules = [node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names] if isinstance(node, ast.Import) else []
        for module in modules:
            parts = module.split(".")
            if parts[0] == "lwmnav" and any(p.startswith("_") and not p.startswith("__") for p in parts):
                found.append(f"{path.relative_to(root)}:{node.lineno} import {module}")
    return found


def test_no_module_or_test_imports_a_private_name_of_another_module():
    """The package, its tests and benchmarks, and the scripts of the docs (docs/*.py and every
    results study's under docs/results/) import lwmnav's public names only."""
    scripts = sorted((ROOT / "docs").glob("*.py")) + python_files(ROOT / "docs" / "results")
    assert len(scripts) > 2, "the docs' scripts were not found"
    found = [hit for path in python_files(SRC, ROOT / "tests", ROOT / "benchmarks") + scripts for hit in private_imports(path)]
    assert found == []


def test_the_checker_sees_private_imports(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text("from lwmnav.data.loader import ImageConfig, _decode\nimport lwmnav.sim._gl\nfrom os import _exit\n")
    assert [h.split(" ", 1)[1] for h in private_imports(sample, tmp_path)] == [
        "from lwmnav.data.loader import _decode", "import lwmnav.sim._gl"]


def test_long_files_say_why():
    unexplained = []
    for path in python_files(SRC):
        lines = len(path.read_text().splitlines())
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        if lines > MAX_LINES and LENGTH_REASON not in " ".join(doc.split()):
            unexplained.append(f"{path.relative_to(ROOT)}: {lines} lines")
    assert unexplained == []


def test_the_command_line_builds_only_the_command_it_runs():
    """`lwmnav --help` imports no torch (it took seconds when every command's config was
    imported to build its flags); a command's own flags are there when it runs."""
    script = ("import sys\nfrom lwmnav.cli import main\n"
              "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
              "print('torch' in sys.modules, 'lwmnav.eval.benchmark' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout.split()
    assert out[-2:] == ["False", "False"]
    from lwmnav.cli import build_parser

    nav = build_parser(["eval", "nav", "--success.max-steps", "3"]).parse_args(["eval", "nav", "--success.max-steps", "3"])
    assert vars(nav)["cfg__success.max_steps"] == "3"
    with pytest.raises(SystemExit):  # another command's flags are not built for this command line
        build_parser(["eval", "wm"]).parse_args(["eval", "nav", "--success.max-steps", "3"])
