"""A benchmark run stopped part-way resumes from the worlds it finished (lwmnav.eval.nav_resume)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

import lwmnav.eval.benchmark as benchmark
from lwmnav.eval.benchmark import CameraConfig, EvalNavConfig, SuccessConfig, eval_nav
from lwmnav.eval.nav_resume import KEY_FILE, PARTIAL_DIR, PartialRun, spec_files
from lwmnav.navigate.specs import named_paths
from lwmnav.machine import cpu_model
from lwmnav.sim.episodes import EpisodeConfig
from test_navigate import SMALL_WORLD

NAVIGATORS = ["oracle", "floor=reflex:ahead:stop_m=median"]


def config(out, max_steps=40) -> EvalNavConfig:
    return EvalNavConfig(navigators=NAVIGATORS, worlds=2, world=SMALL_WORLD, maps=0, progress=False, workers=1, out=str(out),
                         episodes=EpisodeConfig(count=4), camera=CameraConfig(image_size=16), success=SuccessConfig(max_steps=max_steps))


def untimed(result):
    return [{k: v for k, v in r.items() if not k.startswith("act_ms")} for r in result["records"]]


class Stopped(RuntimeError):
    pass


def stop_at_world(monkeypatch, stop_world: int) -> None:
    """run_world as it is, but the run is stopped (as by a lost machine) when it reaches ``stop_world``."""
    real = benchmark.run_world

    def run_world(cfg, navigators, episodes, w, *args, **kwargs):
        if w == stop_world:
            raise Stopped(f"stopped at world {w}")
        return real(cfg, navigators, episodes, w, *args, **kwargs)

    monkeypatch.setattr(benchmark, "run_world", run_world)


def test_a_stopped_benchmark_resumes_from_its_finished_worlds_and_gives_the_unbroken_records(tmp_path, monkeypatch, capsys):
    unbroken = eval_nav(config(tmp_path / "unbroken"))
    assert "resumed" not in unbroken and not (tmp_path / "unbroken" / PARTIAL_DIR).exists()
    assert unbroken["machine"] == {"cpu": cpu_model(), "cores": os.cpu_count()}

    out = tmp_path / "stopped"
    with monkeypatch.context() as patch:
        stop_at_world(patch, 1)
        with pytest.raises(Stopped):
            eval_nav(config(out))
    assert not (out / "nav.json").exists()
    saved = json.loads((out / PARTIAL_DIR / "world-000.json").read_text())
    assert saved["world"] == 0 and set(saved["records"]) == {"oracle", "floor"}
    assert sorted(int(k) for k in saved["records"]["oracle"]) == [0, 2]  # world 0's episodes: k % worlds == 0

    ran = []
    real = benchmark.run_world
    monkeypatch.setattr(benchmark, "run_world", lambda cfg, navs, eps, w, *a, **kw: ran.append(w) or real(cfg, navs, eps, w, *a, **kw))
    bars, real_bar = [], benchmark.progress_bar
    monkeypatch.setattr(benchmark, "progress_bar", lambda **kw: bars.append(kw["initial"]) or real_bar(**kw))
    resumed = eval_nav(config(out))
    assert ran == [1]  # world 0 read back, not run again
    assert bars == [4]  # its 2 episodes x 2 rows start the bar as done, outside this start's rate
    assert "1 world(s) read back" in capsys.readouterr().out
    assert untimed(resumed) == untimed(unbroken) and resumed["metrics"]["oracle"]["sr"] == unbroken["metrics"]["oracle"]["sr"]
    assert resumed["resumed"]["worlds"] == [0] and len(resumed["resumed"]["commits"]) == 1
    assert not (out / PARTIAL_DIR).exists()
    assert json.loads((out / "nav.json").read_text())["resumed"]["worlds"] == [0]


def test_worlds_of_another_config_are_set_aside_not_mixed_in(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    with monkeypatch.context() as patch:
        stop_at_world(patch, 1)
        with pytest.raises(Stopped):
            eval_nav(config(out, max_steps=40))
    ran = []
    real = benchmark.run_world
    monkeypatch.setattr(benchmark, "run_world", lambda cfg, navs, eps, w, *a, **kw: ran.append(w) or real(cfg, navs, eps, w, *a, **kw))
    result = eval_nav(config(out, max_steps=30))  # other rules: world 0's records do not hold for them
    assert ran == [0, 1] and "resumed" not in result
    assert "set aside" in capsys.readouterr().err
    assert (out / f"{PARTIAL_DIR}.stale-0" / "world-000.json").is_file() and not (out / PARTIAL_DIR).exists()
    assert max(r["steps"] for r in result["records"]) <= 30


def test_the_key_holds_a_checksum_of_each_file_a_spec_names(tmp_path):
    run = tmp_path / "wm"
    run.mkdir()
    (run / "model.safetensors").write_bytes(b"weights")
    (run / "checkpoint").mkdir()  # folders inside a run (checkpoints, logs) are not part of the key
    (run / "checkpoint" / "state.json").write_text("{}")
    before = spec_files(f"reflex:planner:{run}:contact_weight=0")
    assert list(before) == [str(run / "model.safetensors")]
    (run / "eval_wm.json").write_text("{}")  # evaluating the run between sittings keeps its key
    (run / "eval_wm.md").write_text("PE")
    assert spec_files(f"reflex:planner:{run}") == before
    (run / "arrival.json").write_text("{}")  # a new arrival rule changes the episodes: a new key
    assert spec_files(f"reflex:planner:{run}") != before
    (run / "arrival.json").unlink()
    (run / "model.safetensors").write_bytes(b"retrained")
    assert spec_files(f"reflex:planner:{run}") != before
    assert spec_files("oracle") == {}


def test_the_key_reads_a_spec_as_the_navigator_builder_does(tmp_path):
    run = tmp_path / "run:1"  # a ':' inside the folder's name, a trailing option after it
    run.mkdir()
    (run / "model.safetensors").write_bytes(b"weights")
    assert named_paths(f"lwm=reflex:escape_deg=90:search:patience=3:planner:{run}:consecutive=2") == [run]
    assert named_paths(f"nomad:{run}:seed=0:arrival=watch") == [run]
    assert named_paths("onnx:exports/policy.onnx:threads=2:seed=1") == [Path("exports/policy.onnx")]
    assert named_paths("blind=reflex:ahead:stop_m=median") == [] and named_paths("oracle") == []
    assert list(spec_files(f"reflex:blindfold:bc:{run}")) == [str(run / "model.safetensors")]
    # a shipped model in either spelling: the same checked folder, the same files in the key
    shipped = spec_files("reflex:planner:pretrained:sim-lwm")
    assert shipped and shipped == spec_files("reflex:planner:pretrained/sim-lwm")
    assert all(Path(f).parent.name == "sim-lwm" for f in shipped)


def test_a_partial_run_of_other_files_or_a_malformed_key_is_set_aside(tmp_path):
    run = tmp_path / "wm"
    run.mkdir()
    (run / "model.safetensors").write_bytes(b"weights")
    cfg = config(tmp_path / "nav")
    specs = {"planner": f"planner:{run}"}
    PartialRun(tmp_path / "nav", cfg, specs, ["planner"]).save(0, {"planner": {}})
    key_file = tmp_path / "nav" / PARTIAL_DIR / KEY_FILE
    assert list(PartialRun(tmp_path / "nav", cfg, specs, ["planner"]).load()) == [0]
    key = json.loads(key_file.read_text())
    key["files"]["planner"][str(run / "arrival.json")] = "0" * 64  # another model file: another run
    key_file.write_text(json.dumps(key))
    assert PartialRun(tmp_path / "nav", cfg, specs, ["planner"]).load() == {}
    PartialRun(tmp_path / "nav", cfg, specs, ["planner"]).save(0, {"planner": {}})
    key_file.write_text("[]")  # a key of the wrong shape is another run's, not a crash
    assert PartialRun(tmp_path / "nav", cfg, specs, ["planner"]).load() == {}
