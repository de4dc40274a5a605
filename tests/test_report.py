"""`lwmnav report RUN_DIR`: tables, figures and maps of a run folder, from saved results only."""

import io
import json
import shutil
from contextlib import redirect_stdout

import numpy as np
import pytest
import torch

from lwmnav.cli import main
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.eval.benchmark import NavConfig, run_eval_nav
from lwmnav.navigate.privileged import OracleNavigator
from lwmnav.figures import compatibility_grid, straight_sequences
from lwmnav.sim import WorldConfig
from lwmnav.eval.benchmark import CameraConfig, SuccessConfig
from lwmnav.sim.episodes import EpisodeConfig
from tiny import WM_FLAGS

TINY = WM_FLAGS + ["--train.max-steps", "12",
    "--train.log-every", "2"]
FIGURES = {"candidates_wm.png", "surface_wm.png", "plans_wm.png", "curves_wm.png", "nav_nav_episode_000.png"}


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("rep")
    data = write_synthetic_dataset(root / "data", num_trajectories=40, length=24, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(data)]) == 0
    run = root / "run"
    assert main(["train", "wm", "--data.dataset", str(data), *TINY, "--train.out", str(run / "wm")]) == 0
    assert main(["eval", "wm", "--checkpoint", str(run / "wm"), "--dataset", str(data)]) == 0
    nav = NavConfig(worlds=1, world=WorldConfig(min_rooms=3, max_rooms=4), maps=1, out=str(run / "nav"), progress=False, episodes=EpisodeConfig(count=1, min_m=2.0, max_m=4.0), camera=CameraConfig(image_size=32), success=SuccessConfig(max_steps=30))
    with redirect_stdout(io.StringIO()):
        run_eval_nav(nav, {"oracle": OracleNavigator()})
    return run


def test_report_holds_every_table_and_figure(run_dir, tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["report", str(run_dir), "--out", str(out), "--plans", "2"]) == 0
    printed = capsys.readouterr().out
    assert "not included" not in printed
    assert FIGURES <= {p.name for p in out.glob("*.png")}
    md = (out / "report.md").read_text()
    for name in FIGURES:
        assert f"({name})" in md, name
    assert "| model |" in md and "ACC3" in md  # eval_wm.md
    assert "oracle" in (out / "report.md").read_text()  # nav table
    assert str(run_dir / "wm") in md  # says which checkpoint made the figures
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == md.count("![")  # self-contained
    assert "<table>" in html


def test_surface_peak_is_the_best_scored_grid_point(run_dir):
    from lwmnav.train.wm import load_world_model

    model = load_world_model(run_dir / "wm")
    obs, goal = torch.randn(3, 32, 32), torch.randn(3, 32, 32)
    grid = compatibility_grid(model, obs, goal, horizon=8, extent=3.0, points=9)
    iy, ix = np.unravel_index(np.argmax(grid.scores), grid.scores.shape)
    assert grid.peak == (pytest.approx(grid.xs[ix]), pytest.approx(grid.ys[iy]))
    # and the grid's scores are the model's own for the straight sequence to each point
    ends = np.array([[grid.xs[ix], grid.ys[iy]], [grid.xs[0], grid.ys[0]]])
    direct = model.score(obs, goal, torch.from_numpy(straight_sequences(ends, 8)).float())[:, -1]
    assert direct[0].item() == pytest.approx(grid.scores[iy, ix], abs=1e-5)
    assert direct[1].item() == pytest.approx(grid.scores[0, 0], abs=1e-5)
    seq = straight_sequences(np.array([[2.0, 2.0]]), 4)[0]
    assert np.allclose(seq[:, :2], [[0.5, 0.5], [1, 1], [1.5, 1.5], [2, 2]]) and np.allclose(seq[:, 2], np.pi / 4)


def test_missing_inputs_are_named_and_the_rest_is_written(run_dir, tmp_path, capsys):
    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken)
    (broken / "wm" / "tokenizer.safetensors").unlink()
    config = (broken / "wm" / "config.yaml")
    config.write_text(config.read_text().replace(str(json.loads((run_dir / "wm" / "eval_wm.json").read_text())["dataset"]), "/nowhere/data"))
    (broken / "nav" / "maps" / "episode_000.png").unlink()
    assert main(["report", str(broken)]) == 0
    printed = capsys.readouterr().out
    assert "tokenizer.safetensors" in printed and "/nowhere/data" in printed and "episode maps are missing" in printed
    out = broken / "report"
    names = {p.name for p in out.glob("*.png")}
    assert "candidates_wm.png" in names and "curves_wm.png" in names  # what could be made, was
    assert "surface_wm.png" not in names
    md = (out / "report.md").read_text()
    assert "## Not included" in md and "/nowhere/data" in md and "ACC3" in md
    assert main(["report", str(tmp_path / "missing")]) == 2
