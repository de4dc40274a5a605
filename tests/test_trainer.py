"""The shared trainer: schedule, checkpoints, resume, and DDP under torchrun (gloo)."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from lwmnav.machine import cpu_model, head_commit
from lwmnav.train.trainer import EpochSampler, TrainConfig, lr_factor, train
from tiny import fit


class ToyData(torch.utils.data.Dataset):
    """y = x·w + noise that depends on (epoch, index), like the real sample datasets."""

    def __init__(self, n=64):
        g = torch.Generator().manual_seed(0)
        self.x = torch.randn(n, 4, generator=g)
        self.w = torch.tensor([1.0, -2.0, 0.5, 3.0])

    def __len__(self):
        return len(self.x)

    def __getitem__(self, key):
        epoch, i = key
        noise = torch.randn(1, generator=torch.Generator().manual_seed(epoch * 1000 + i))
        return {"x": self.x[i], "y": self.x[i] @ self.w + 0.01 * noise[0]}


def toy_loss(model, batch):
    loss = ((model(batch["x"]).squeeze(-1) - batch["y"]) ** 2).mean()
    return loss, {"mse": loss.item()}


def toy_model():
    torch.manual_seed(0)
    return torch.nn.Linear(4, 1)


def cfg(out, **kw):
    base = dict(out=str(out), epochs=3, batch_size=8, lr=0.5, workers=0, checkpoint_every=5, log_every=2)
    base.update(kw)
    return TrainConfig(**base)


def test_schedule_warms_up_then_decays():
    f = [lr_factor(s, 100, 10, 0.05) for s in range(100)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(f[10:], f[11:]))
    assert f[-1] == pytest.approx(0.05, abs=1e-3)


def test_sampler_shards_and_resumes():
    full = list(EpochSampler(10, seed=1, rank=0, world=1))
    s = EpochSampler(10, seed=1, rank=0, world=1)
    s.set_position(0, 4)
    assert list(s) == full[4:]
    r0, r1 = list(EpochSampler(10, 1, 0, 2)), list(EpochSampler(10, 1, 1, 2))
    assert not {i for _, i in r0} & {i for _, i in r1} and len(r0) == len(r1) == 5


def test_training_reduces_loss_and_writes_run(tmp_path):
    data = ToyData()
    initial = toy_loss(toy_model(), {"x": data.x, "y": data.x @ data.w})[0].item()
    summary = fit(cfg(tmp_path / "run"), toy_model(), data, toy_loss)
    assert summary["steps"] == 24 and summary["final_loss"] < 0.1 * initial
    assert (tmp_path / "run" / "model.safetensors").is_file()
    state = json.loads((tmp_path / "run" / "checkpoint" / "state.json").read_text())
    assert state["step"] == 24
    assert any((tmp_path / "run" / "tb").iterdir())
    # the recipe of a trained model names the code that trained it
    written = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert written["commit"] == head_commit() and len(written["commit"]) >= 7


def test_the_commit_recorded_is_the_one_the_process_started_on(monkeypatch):
    """A commit made while a demo runs must not be what its later stages record: the process
    runs the code it started with, so git is asked once."""
    from lwmnav import machine

    calls = []

    def fake_run(*args, **kwargs):
        calls.append(args)
        return subprocess.CompletedProcess(args, 0, stdout=f"c0ffee{len(calls)}\n", stderr="")

    monkeypatch.setattr(machine, "_process_commit", None)
    monkeypatch.setattr(machine.subprocess, "run", fake_run)
    assert machine.head_commit() == "c0ffee1"
    assert machine.head_commit() == "c0ffee1" and len(calls) == 1  # HEAD moved on: still the first answer


def test_resume_continues_at_the_same_step_and_learning_rate(tmp_path):
    straight = fit(cfg(tmp_path / "a"), toy_model(), ToyData(), toy_loss)

    calls = {"n": 0}

    def crashing_loss(model, batch):
        calls["n"] += 1
        if calls["n"] == 13:  # after the checkpoint at step 10
            raise KeyboardInterrupt
        return toy_loss(model, batch)

    with pytest.raises(KeyboardInterrupt):
        fit(cfg(tmp_path / "b"), toy_model(), ToyData(), crashing_loss)
    # the interruption writes a checkpoint of the 12 steps done; the one of step 10 is kept as the older
    state = json.loads((tmp_path / "b" / "checkpoint" / "state.json").read_text())
    assert state["step"] == 12
    assert json.loads((tmp_path / "b" / "checkpoint.prev" / "state.json").read_text())["step"] == 10
    expected_lr = 0.5 * lr_factor(12, 24, 2, 0.05)  # the rate of the next step
    assert state["lr"] == pytest.approx(expected_lr)
    torch.manual_seed(123)  # a different global state must not matter
    resumed = fit(cfg(tmp_path / "b", resume=True), torch.nn.Linear(4, 1), ToyData(), toy_loss)
    assert resumed["steps"] == straight["steps"] == 24
    a, b = load_file(str(tmp_path / "a" / "model.safetensors")), load_file(str(tmp_path / "b" / "model.safetensors"))
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)
    # each sitting is recorded: where it began and ended, its time and torch threads
    assert [(s["first_step"], s["last_step"]) for s in state["sittings"]] == [(0, 12)]
    assert [(s["first_step"], s["last_step"]) for s in resumed["sittings"]] == [(0, 12), (12, 24)]
    assert all(s["seconds"] >= 0 and s["torch_threads"] == torch.get_num_threads() and s["processes"] == 1 for s in resumed["sittings"])
    assert all(s["cpu"] == cpu_model() for s in resumed["sittings"])
    assert straight["sittings"] == [{**straight["sittings"][0], "first_step": 0, "last_step": 24}]


def test_a_checkpoint_without_sittings_stands_for_one_of_unknown_time():
    from lwmnav.train.trainer import earlier_sittings_of

    assert earlier_sittings_of({"step": 6000}) == [{"first_step": 0, "last_step": 6000, "seconds": None}]
    assert earlier_sittings_of({"step": 0}) == []
    assert earlier_sittings_of({"step": 7, "sittings": [{"first_step": 0, "last_step": 7}]}) == [{"first_step": 0, "last_step": 7}]


def test_resume_without_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint to resume from"):
        fit(cfg(tmp_path / "none", resume=True), toy_model(), ToyData(), toy_loss)


SCRIPT = textwrap.dedent(
    """
    import sys, torch, torch.distributed as dist
    from safetensors.torch import save_file
    sys.path.insert(0, {tests!r})
    from test_trainer import ToyData, toy_loss, toy_model, cfg
    from tiny import fit
    model = toy_model()
    def loss(m, batch):
        # under DDP the objective still calls the plain module (nn.Linear's attributes, not DDP's)
        assert m.in_features == 4 and m.weight is model.weight
        return toy_loss(m, batch)
    summary = fit(cfg({out!r}, epochs=2), model, ToyData(), loss)
    rank = dist.get_rank()
    save_file({{k: v.contiguous() for k, v in model.state_dict().items()}}, {out!r} + f"/rank{{rank}}.safetensors")
    print("steps", summary["steps"], "processes", summary["processes"])
    dist.destroy_process_group()
    """
)


def test_torchrun_two_processes_keep_identical_weights(tmp_path):
    script = tmp_path / "ddp.py"
    out = tmp_path / "ddp"
    script.write_text(SCRIPT.format(tests=str(Path(__file__).parent), out=str(out)))
    torchrun = Path(sys.executable).with_name("torchrun")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [str(torchrun), "--standalone", "--nproc_per_node", "2", str(script)], capture_output=True, text=True, timeout=300, env=env
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "steps 16 processes 2" in proc.stdout  # 64 samples / global batch 8 = 8 steps per epoch, 2 epochs
    w0, w1 = load_file(str(out / "rank0.safetensors")), load_file(str(out / "rank1.safetensors"))
    for k in w0:
        torch.testing.assert_close(w0[k], w1[k], rtol=0, atol=0)
    init = toy_model().state_dict()
    assert not torch.allclose(w0["weight"], init["weight"])


def test_tensorboard_scalars_are_means_over_the_log_interval(tmp_path):
    from lwmnav.report import tensorboard_scalars

    seen = []

    def recording_loss(model, batch):
        loss, metrics = toy_loss(model, batch)
        seen.append(loss.item())
        return loss, {"mse": loss.item(), "step_mark": float(len(seen))}

    fit(cfg(tmp_path / "run", log_every=4), toy_model(), ToyData(), recording_loss)
    scalars = tensorboard_scalars(tmp_path / "run", ["train/loss", "train/step_mark"])
    steps, losses = scalars["train/loss"]
    assert list(steps[:3]) == [4, 8, 12]
    for s, v in zip(steps, losses):
        assert v == pytest.approx(sum(seen[s - 4 : s]) / 4, rel=1e-5)
    assert list(scalars["train/step_mark"][1][:2]) == [2.5, 6.5]  # mean of 1..4, 5..8


class ToyRegressor(torch.nn.Linear):
    """A model family in the trainer's pattern: its own loss(batch)."""

    def __init__(self):
        super().__init__(4, 1)

    def loss(self, batch):
        return toy_loss(self, batch)


def test_the_trainer_trains_a_models_own_loss_and_refuses_a_model_without_one(tmp_path):
    torch.manual_seed(0)
    own = train(cfg(tmp_path / "own"), ToyRegressor(), ToyData())
    torch.manual_seed(0)
    plain = torch.nn.Linear(4, 1)
    through_objective = fit(cfg(tmp_path / "fn"), plain, ToyData(), toy_loss)
    assert own["steps"] == through_objective["steps"] and own["final_loss"] == pytest.approx(through_objective["final_loss"])
    with pytest.raises(TypeError, match="no loss\\(batch\\) method"):
        train(cfg(tmp_path / "none"), torch.nn.Linear(4, 1), ToyData())


def test_a_cli_command_leaves_the_process_group_it_ran_in(tmp_path, capsys):
    # torchrun's ranks run `lwmnav …` in an initialised group; the command leaves it before the
    # interpreter's teardown, where gloo's threads can abort the process and NCCL stalls a peer
    import torch.distributed as dist

    from lwmnav.cli import main

    dist.init_process_group("gloo", init_method=f"file://{tmp_path / 'store'}", rank=0, world_size=1)
    assert dist.is_initialized()
    assert main(["pretrained"]) == 0
    assert not dist.is_initialized()
    assert main(["pretrained"]) == 0  # and a command outside any group runs as before
