"""`--device` of the commands that read a trained model (eval wm, label, eval policy, eval nav,
map build): the names, what they resolve to here, the adapter that runs a model on a GPU behind
its CPU interface, and the one-line errors. The GPU path itself needs a GPU (docs/guides/training.md)."""

from __future__ import annotations

import json

import pytest
import torch

from lwmnav.cli import main
from lwmnav.config import ConfigError
from lwmnav.eval.benchmark import EvalNavConfig
from lwmnav.eval.policy_metrics import EvalPolicyConfig
from lwmnav.eval.wm_metrics import EvalWMConfig
from lwmnav.label import LabelConfig
from lwmnav.eval.calibrate import CalibrateArrivalConfig
from lwmnav.models.device import OnDevice, check_device_name, on_device, resolve_device
from lwmnav.models.world_model import WorldModel
from lwmnav.topomap.build import MapBuildConfig

from test_wm_cli import TINY, data  # noqa: F401 - the module's dataset fixture

NO_GPU = not torch.cuda.is_available()


def test_device_names_resolve_or_say_what_torch_sees():
    for name in ("auto", "cpu", "cuda", "cuda:1"):
        check_device_name(name)
    for bad in ("gpu", "cuda:x", "CPU", ""):
        with pytest.raises(ConfigError, match="must be auto, cpu, cuda or cuda:N"):
            check_device_name(bad)
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto") == torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if NO_GPU:
        with pytest.raises(ConfigError, match=r"`device` cuda:0: torch sees 0 CUDA device\(s\) here"):
            resolve_device("cuda:0")
    for cls, kwargs in ((EvalWMConfig, {"checkpoint": "r", "dataset": "d"}), (EvalPolicyConfig, {"checkpoint": "r", "dataset": "d"}),
                        (LabelConfig, {"world_model": "r", "dataset": "d"}), (EvalNavConfig, {}), (MapBuildConfig, {}),
                        (CalibrateArrivalConfig, {"run": "r", "dataset": "d"})):
        assert cls(**kwargs).device == "auto"
        with pytest.raises(ConfigError, match="`device` must be auto"):
            cls(**kwargs, device="gpu0")
    assert EvalNavConfig().torch_device == str(resolve_device("auto"))


def test_a_model_on_a_device_keeps_its_interface():
    """OnDevice moves tensor arguments in and tensor results (NamedTuples too) back, and passes
    every other attribute through; on the CPU `on_device` leaves the model as it is."""
    from test_navigate import arc_candidates, tiny_world_model

    model = tiny_world_model().eval()
    assert on_device(model, "cpu") is model
    wrapped = OnDevice(model, torch.device("cpu"))
    obs, goal = torch.rand(2, 3, 32, 32), torch.rand(2, 3, 32, 32)
    candidates = torch.as_tensor(arc_candidates().sequences).float()
    torch.testing.assert_close(wrapped.score(obs, goal, candidates), model.score(obs, goal, candidates))
    plan, direct = wrapped.plan(obs, goal, candidates), model.plan(obs, goal, candidates)
    assert type(plan) is type(direct)
    torch.testing.assert_close(plan.waypoints, direct.waypoints)
    assert wrapped.cfg is model.cfg and wrapped.image_size == model.image_size and isinstance(wrapped.module_, WorldModel)


def test_commands_take_the_device_flag(data, tmp_path, capsys):  # noqa: F811 - the fixture
    run = tmp_path / "run"
    assert main(["train", "wm", "--config", "configs/wm/tiny-p.yaml", "--data.dataset", str(data), "--train.out", str(run),
                 "--train.max-steps", "2", *TINY]) == 0
    flags = ["--checkpoint", str(run), "--dataset", str(data), "--stride", "8", "--gap-min", "2"]
    assert main(["eval", "wm", *flags, "--device", "cpu", "--out", str(tmp_path / "cpu.json")]) == 0
    assert main(["eval", "wm", *flags, "--out", str(tmp_path / "auto.json")]) == 0  # auto: the CPU here
    cpu, auto = (json.loads((tmp_path / f"{n}.json").read_text())["metrics"] for n in ("cpu", "auto"))
    assert cpu["pe"] == auto["pe"] and cpu["acc3"] == auto["acc3"]
    capsys.readouterr()
    if NO_GPU:
        assert main(["eval", "wm", *flags, "--device", "cuda"]) == 2
        assert "`device` cuda: torch sees 0 CUDA device(s) here" in capsys.readouterr().err
        assert main(["label", "--world-model", str(run), "--dataset", str(data), "--device", "cuda:0", "--max-pairs", "4"]) == 2
        assert "torch sees 0 CUDA device(s)" in capsys.readouterr().err
        assert main(["calibrate", "arrival", "--run", str(run), "--dataset", str(data), "--device", "cuda", "--max-pairs", "4"]) == 2
        assert "torch sees 0 CUDA device(s)" in capsys.readouterr().err
    rule_file = run / "arrival.json"
    assert main(["calibrate", "arrival", "--run", str(run), "--dataset", str(data), "--device", "cpu", "--max-pairs", "40"]) == 0
    assert json.loads(rule_file.read_text())["calibration"]["pairs"] == 40
    assert main(["eval", "wm", *flags, "--device", "tpu"]) == 2
    assert "`device` must be auto, cpu, cuda or cuda:N. Got 'tpu'" in capsys.readouterr().err
