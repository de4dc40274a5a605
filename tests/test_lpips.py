"""LPIPS in `eval nav` from a user-supplied torchvision AlexNet state dict (issue #26)."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stdout

import numpy as np
import pytest
import torch
import torchvision

from lwmnav.config import add_config_arguments, config_from_args, from_dict
from lwmnav.errors import LwmnavError
from lwmnav.eval.benchmark import EvalNavConfig, eval_nav, read_nav_json, run_eval_nav
from lwmnav.rescore import rescore_nav
from lwmnav.eval.lpips_metric import LpipsMetric
from lwmnav.navigate.privileged import StillNavigator
from lwmnav.errors import EncoderWeightsError
from lwmnav.sim import WorldConfig

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def alexnet_file(tmp_path_factory):
    """A random-weight AlexNet in torchvision's own key layout (features.*, classifier.*)."""
    torch.manual_seed(0)
    state = torchvision.models.alexnet(weights=None).state_dict()
    path = tmp_path_factory.mktemp("lpips") / "alexnet.pth"
    torch.save(state, path)
    return path, state


def textured(size: int = 64, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, size=(size // 8, size // 8, 3), dtype=np.uint8)
    return np.kron(coarse, np.ones((8, 8, 1), dtype=np.uint8))


def test_distance_is_zero_to_itself_and_grows_with_a_shift(alexnet_file):
    path, state = alexnet_file
    metric = LpipsMetric(path)
    # the file's weights, not the random trunk lpips built, are what runs
    loaded = metric.model.state_dict()
    assert torch.equal(loaded["net.slice1.0.weight"], state["features.0.weight"])
    assert torch.equal(loaded["net.slice5.10.bias"], state["features.10.bias"])
    image = textured()
    same, shifted, other = metric.distances([image, np.roll(image, 8, axis=1), textured(seed=1)], image)
    assert same == 0.0
    assert shifted > 1e-4 and other > 1e-4
    assert metric.min_distance([np.roll(image, 8, axis=1), image], image) == 0.0
    # views smaller than AlexNet's pooling allows are upsampled, not refused
    small = textured(16)
    assert metric.distances([small], small)[0] == 0.0 and metric.distances([np.roll(small, 4, axis=0)], small)[0] > 0


def test_a_wrong_backbone_file_is_named_with_what_is_wrong(tmp_path, alexnet_file):
    _, state = alexnet_file
    broken = {k: v for k, v in state.items() if k != "features.3.weight"}
    broken["features.13.weight"] = torch.zeros(1)
    torch.save(broken, tmp_path / "broken.pth")
    with pytest.raises(EncoderWeightsError, match=r"broken\.pth: not a torchvision AlexNet.*missing \['features\.3\.weight'\]"
                                                  r".*unexpected \['features\.13\.weight'\]"):
        LpipsMetric(tmp_path / "broken.pth")
    torch.save({**state, "features.0.weight": torch.zeros(64, 3, 3, 3)}, tmp_path / "shape.pth")
    with pytest.raises(EncoderWeightsError, match=r"shape\.pth.*features\.0\.weight: file \(64, 3, 3, 3\) vs AlexNet \(64, 3, 11, 11\)"):
        LpipsMetric(tmp_path / "shape.pth")
    vgg_like = {"features.0.weight": torch.zeros(64, 3, 3, 3), "features.0.bias": torch.zeros(64)}
    torch.save(vgg_like, tmp_path / "vgg.pth")
    with pytest.raises(EncoderWeightsError, match=r"vgg\.pth.*missing \['features\.3\.weight'"):
        LpipsMetric(tmp_path / "vgg.pth")
    (tmp_path / "notes.pth").write_text("not weights")
    with pytest.raises(EncoderWeightsError, match=r"notes\.pth: not a readable LPIPS backbone"):
        LpipsMetric(tmp_path / "notes.pth")
    with pytest.raises(FileNotFoundError, match=r"absent\.pth: LPIPS backbone file not found"):
        LpipsMetric(tmp_path / "absent.pth")


class RecordingStill(StillNavigator):
    """Stands still and keeps the goal image and every view it is shown."""

    def __init__(self):
        self.goals, self.views = [], []

    def reset(self, goal_image):
        self.goals.append(goal_image)

    def act(self, image):
        self.views.append(image)
        return super().act(image)


def nav_config(tmp_path, **overrides) -> EvalNavConfig:
    base = dict(navigators=["oracle", "still"], episodes=2, worlds=1, world=WorldConfig(min_rooms=3, max_rooms=4), image_size=32,
                min_m=2.0, max_m=5.0, max_steps=40, maps=0, out=str(tmp_path / "nav"), progress=False)
    return from_dict(EvalNavConfig, {**base, **overrides})  # the flat names of before the sections still load


def test_eval_nav_reports_lpips_only_with_a_backbone(tmp_path, alexnet_file):
    path, _ = alexnet_file
    with redirect_stdout(io.StringIO()):
        result = eval_nav(nav_config(tmp_path, lpips_backbone=str(path)))
    records = {name: [r for r in result["records"] if r["navigator"] == name] for name in ("oracle", "still")}
    assert all(isinstance(r["lpips_min"], float) and r["lpips_min"] >= 0 for rs in records.values() for r in rs)
    oracle = records["oracle"]
    assert all(r["success"] for r in oracle)
    assert result["metrics"]["oracle"]["lpips"] == pytest.approx(np.mean([r["lpips_min"] for r in oracle]))
    # arriving at the goal pose brings a view closer to the goal image than the start's
    still_by_episode = {r["episode"]: r["lpips_min"] for r in records["still"]}
    assert all(r["lpips_min"] < still_by_episode[r["episode"]] for r in oracle)
    # no successful episode: no LPIPS value, not a zero
    assert result["metrics"]["still"]["lpips"] is None
    md = (tmp_path / "nav" / "nav.md").read_text()
    assert "LPIPS (min, successes)" in md and "| still |" in md and "— |" in md.split("| still |")[1].splitlines()[0]
    assert "alexnet.pth" in md
    # a rescored nav.json keeps the values
    with redirect_stdout(io.StringIO()):
        rescored = rescore_nav(tmp_path / "nav" / "nav.json")
    assert rescored["metrics"]["oracle"]["lpips"] == pytest.approx(result["metrics"]["oracle"]["lpips"])
    # results folders keep nav.json gzip-compressed: it reads and rescores the same
    import gzip

    packed = tmp_path / "nav" / "nav.json.gz"
    packed.write_bytes(gzip.compress((tmp_path / "nav" / "nav.json").read_bytes()))
    with redirect_stdout(io.StringIO()):
        again = rescore_nav(packed)
    assert again["metrics"] == rescored["metrics"] and read_nav_json(packed)["metrics"] == rescored["metrics"]

    # the episode's value is the smallest over the views: a robot that stands still sees one view throughout
    cfg = nav_config(tmp_path, episodes=1, max_steps=3, lpips_backbone=str(path), out=str(tmp_path / "still"))
    still = RecordingStill()
    with redirect_stdout(io.StringIO()):
        record = run_eval_nav(cfg, {"still": still})["records"][0]
    metric = LpipsMetric(path)
    assert len(still.views) == 3
    assert record["lpips_min"] == pytest.approx(metric.min_distance(still.views, still.goals[0]), abs=1e-6)

    with redirect_stdout(io.StringIO()):
        plain = eval_nav(nav_config(tmp_path, out=str(tmp_path / "plain")))
    assert all(r["lpips_min"] is None for r in plain["records"])
    assert all("lpips" not in m for m in plain["metrics"].values())
    assert "LPIPS" not in (tmp_path / "plain" / "nav.md").read_text()
    assert json.loads((tmp_path / "plain" / "nav.json").read_text())["config"]["lpips_backbone"] == ""


def test_the_flag_is_parsed_and_a_wrong_file_fails_before_any_episode(tmp_path):
    import argparse

    parser = argparse.ArgumentParser()
    add_config_arguments(parser, EvalNavConfig)
    cfg = config_from_args(EvalNavConfig, parser.parse_args(["--lpips-backbone", str(tmp_path / "w.pth")]))
    assert cfg.lpips_backbone == str(tmp_path / "w.pth")
    torch.save({"features.0.weight": torch.zeros(1)}, tmp_path / "w.pth")
    with pytest.raises(LwmnavError, match=r"w\.pth"):
        eval_nav(nav_config(tmp_path, lpips_backbone=str(tmp_path / "w.pth")))
    assert not (tmp_path / "nav").exists()
