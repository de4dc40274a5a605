"""Fault injection on the training side (#22 items 2-5, 7, 14-17; #23 item 6): run folders that
hold a run, artefacts of another dataset, resume with changed settings, unreadable frames,
corrupt checkpoints, time-limited schedules, bad intervals, the CLI's error path, progress in
logs and the demo's cap report."""

import io
import json
import os
import re
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from lwmnav.cli import main
from lwmnav.config import ConfigError, field
from lwmnav.data.loader import UnreadableFrameError
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.errors import LwmnavError
from lwmnav.progress import ProgressLines, progress_bar
from lwmnav.train import run_folder, trainer
from lwmnav.train.trainer import (
    BadFrameBudgetError,
    CheckpointError,
    RunFolderError,
    TrainConfig,
    lr_factor,
)
from tiny import WM_FLAGS, fit

pytestmark = pytest.mark.usefixtures("one_thread")


class ToyData(torch.utils.data.Dataset):
    """y = x·w + noise drawn from (epoch, index); items listed in ``bad`` have an unreadable frame."""

    def __init__(self, n=64, bad=()):
        g = torch.Generator().manual_seed(0)
        self.x = torch.randn(n, 4, generator=g)
        self.w = torch.tensor([1.0, -2.0, 0.5, 3.0])
        self.bad = set(bad)

    def __len__(self):
        return len(self.x)

    def __getitem__(self, key):
        epoch, i = key
        if i in self.bad:
            raise UnreadableFrameError(Path(f"/data/traj{i}/3.jpg"), "image file is truncated")
        noise = torch.randn(1, generator=torch.Generator().manual_seed(epoch * 1000 + i))
        return {"x": self.x[i], "y": self.x[i] @ self.w + 0.01 * noise[0]}


def toy_loss(model, batch):
    loss = ((model(batch["x"]).squeeze(-1) - batch["y"]) ** 2).mean()
    return loss, {}


def toy_model():
    torch.manual_seed(0)
    return torch.nn.Linear(4, 1)


def cfg(out, **kw):
    base = dict(out=str(out), epochs=3, batch_size=8, lr=0.5, workers=0, checkpoint_every=5, log_every=2)
    base.update(kw)
    return TrainConfig(**base)


@dataclass
class ToyModelConfig:
    width: int = field(4, help="width")


@dataclass
class ToyRun:
    model: ToyModelConfig = field(default_factory=ToyModelConfig, help="model")
    train: TrainConfig = field(default_factory=TrainConfig, help="optimisation")


def weights(run_dir):
    return load_file(str(Path(run_dir) / "model.safetensors"))


def assert_same_weights(a, b):
    wa, wb = weights(a), weights(b)
    for k in wa:
        torch.testing.assert_close(wa[k], wb[k], rtol=0, atol=0)


# ---------------------------------------------------------------------------------------
# Item 2: a run folder holds one run


def test_a_folder_with_a_run_is_refused_without_resume_or_overwrite(tmp_path):
    out = tmp_path / "run"
    fit(cfg(out, epochs=1), toy_model(), ToyData(), toy_loss)
    with pytest.raises(RunFolderError) as err:
        fit(cfg(out, epochs=1), toy_model(), ToyData(), toy_loss)
    message = str(err.value)
    assert str(out) in message and "--train.resume" in message and "--train.overwrite" in message and "\n" not in message
    assert "checkpoint" in message and "summary.json" in message and "model.safetensors" in message

    (out / "eval_wm.json").write_text("{}")
    summary = fit(cfg(out, epochs=2, overwrite=True), toy_model(), ToyData(), toy_loss)
    assert summary["steps"] == 16
    assert json.loads((out / "checkpoint" / "state.json").read_text())["step"] == 16
    # the replaced run's checkpoints are gone: the older one is this run's step 15
    assert json.loads((out / "checkpoint.prev" / "state.json").read_text())["step"] == 15
    with pytest.raises(ConfigError, match="give one, not both"):
        cfg(out, resume=True, overwrite=True)


def test_a_folder_without_a_run_is_used_as_is(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "world_model.yaml").write_text("width: 4\n")  # what a command writes before training
    assert fit(cfg(out, epochs=1), toy_model(), ToyData(), toy_loss)["steps"] == 8


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    root = tmp_path_factory.mktemp("fp")
    a = write_synthetic_dataset(root / "a", num_trajectories=8, length=30, image_size=(32, 32), seed=0)
    b = write_synthetic_dataset(root / "b", num_trajectories=8, length=30, image_size=(32, 32), seed=1)
    return a, b


def test_action_artefacts_are_refitted_for_another_dataset_and_refused_on_resume(datasets, tmp_path, capsys):
    from lwmnav.actions import CandidateSet
    from lwmnav.train.vocabulary import ArtefactMismatchError, VocabularyConfig, ensure_vocabulary

    a, b = datasets
    out = tmp_path / "run"
    ensure_vocabulary(VocabularyConfig(dataset=str(a), out=str(out), horizon=4, centres=8))
    fitted_a = CandidateSet.load(out / "candidates.safetensors").sequences
    record = json.loads((out / "vocabulary.json").read_text())["fitted_on"]
    assert len(record["dataset_fingerprint"]) == 16 and record["horizon"] == 4
    capsys.readouterr()

    stamp = (out / "candidates.safetensors").stat().st_mtime_ns
    ensure_vocabulary(VocabularyConfig(dataset=str(a), out=str(out), horizon=4, centres=8))  # same data: kept
    assert (out / "candidates.safetensors").stat().st_mtime_ns == stamp and "refitting" not in capsys.readouterr().out

    with pytest.raises(ArtefactMismatchError, match="dataset_fingerprint.*cannot resume on them.*--train.overwrite"):
        ensure_vocabulary(VocabularyConfig(dataset=str(b), out=str(out), horizon=4, centres=8), resume=True)
    ensure_vocabulary(VocabularyConfig(dataset=str(b), out=str(out), horizon=4, centres=8))
    said = capsys.readouterr().out
    assert f"{out}: refitting candidates.safetensors and tokenizer.safetensors: fitted on other data" in said
    fitted_b = CandidateSet.load(out / "candidates.safetensors").sequences
    assert not np.allclose(fitted_a, fitted_b)

    ensure_vocabulary(VocabularyConfig(dataset=str(b), out=str(out), horizon=5, centres=8))  # another horizon
    assert "horizon: 4 → 5" in capsys.readouterr().out
    assert CandidateSet.load(out / "candidates.safetensors").horizon == 5


# ---------------------------------------------------------------------------------------
# Item 3: resume with changed settings


def test_resume_refuses_settings_it_cannot_honour_and_allows_bookkeeping(tmp_path):
    out = tmp_path / "run"

    def run(train_cfg, width=4, loss=toy_loss):
        return fit(train_cfg, toy_model(), ToyData(), loss, run_config=ToyRun(ToyModelConfig(width), train_cfg))

    calls = {"n": 0}

    def interrupted(model, batch):
        calls["n"] += 1
        if calls["n"] == 8:
            raise KeyboardInterrupt
        return toy_loss(model, batch)

    with pytest.raises(KeyboardInterrupt):
        run(cfg(out), loss=interrupted)
    with pytest.raises(RunFolderError) as err:
        run(cfg(out, resume=True, lr=0.1, epochs=4), width=8)
    message = str(err.value)
    assert "model.width: 4 → 8" in message and "train.lr: 0.5 → 0.1" in message and "train.epochs: 3 → 4" in message
    assert "train.resume" not in message.split("settings:")[1].split("(")[0]  # resume itself is no change
    # when to stop, log and save may change; the run ends as an uninterrupted one does
    resumed = run(cfg(out, resume=True, max_minutes=30.0, log_every=3, checkpoint_every=7, bad_frame_budget=2))
    straight = fit(cfg(tmp_path / "straight"), toy_model(), ToyData(), toy_loss)
    assert resumed["steps"] == straight["steps"] == 24
    assert_same_weights(out, tmp_path / "straight")


# ---------------------------------------------------------------------------------------
# Item 4: unreadable frames, and a checkpoint on any exception


def test_unreadable_frames_are_skipped_deterministically_within_the_budget(tmp_path, capsys):
    bad = (3, 17, 40)
    first = fit(cfg(tmp_path / "a", bad_frame_budget=20), toy_model(), ToyData(bad=bad), toy_loss)
    err = capsys.readouterr().err
    assert "warning: /data/traj3/3.jpg: unreadable frame, skipped" in err
    skips = err.count("unreadable frame, skipped")
    # each bad item is drawn once per epoch (9), and a replacement drawn for one may be bad too
    assert first["steps"] == 24 and first["bad_frames"] == skips and 9 <= skips <= 12
    assert json.loads((tmp_path / "a" / "checkpoint" / "state.json").read_text())["bad_frames"] == skips
    from lwmnav.report import tensorboard_scalars

    assert tensorboard_scalars(tmp_path / "a", ["train/bad_frames"])["train/bad_frames"][1][-1] == skips
    again = fit(cfg(tmp_path / "b", bad_frame_budget=20), toy_model(), ToyData(bad=bad), toy_loss)
    assert again["bad_frames"] == skips
    assert_same_weights(tmp_path / "a", tmp_path / "b")


@pytest.mark.parametrize("workers", [0, 2])
def test_past_the_budget_training_stops_with_one_line_and_a_checkpoint(tmp_path, workers):
    out = tmp_path / f"w{workers}"
    with pytest.raises(BadFrameBudgetError) as err:
        fit(cfg(out, bad_frame_budget=2, workers=workers), toy_model(), ToyData(bad=(3, 17, 40)), toy_loss)
    message = str(err.value)
    assert "\n" not in message and "unreadable frame, past the budget of 2 skipped frames (--train.bad-frame-budget)" in message
    assert message.startswith("/data/traj")
    assert (out / "checkpoint" / "state.json").is_file()  # the steps done are saved


def test_an_exception_in_the_loop_saves_the_steps_done_and_resume_is_exact(tmp_path):
    calls = {"n": 0}

    def failing(model, batch):
        calls["n"] += 1
        if calls["n"] == 8:  # step 8, after the checkpoint of step 5
            raise RuntimeError("CUDA error: an illegal memory access")
        return toy_loss(model, batch)

    with pytest.raises(RuntimeError, match="illegal memory access"):
        fit(cfg(tmp_path / "b"), toy_model(), ToyData(), failing)
    assert json.loads((tmp_path / "b" / "checkpoint" / "state.json").read_text())["step"] == 7
    fit(cfg(tmp_path / "b", resume=True), toy_model(), ToyData(), toy_loss)
    fit(cfg(tmp_path / "a"), toy_model(), ToyData(), toy_loss)
    assert_same_weights(tmp_path / "a", tmp_path / "b")


# ---------------------------------------------------------------------------------------
# Item 5: two checkpoints, fallback, corrupt files named


def interrupted_run(out, at_call=13):
    calls = {"n": 0}

    def loss(model, batch):
        calls["n"] += 1
        if calls["n"] == at_call:
            raise KeyboardInterrupt
        return toy_loss(model, batch)

    with pytest.raises(KeyboardInterrupt):
        fit(cfg(out), toy_model(), ToyData(), loss)


def test_a_newest_checkpoint_that_does_not_load_falls_back_to_the_older(tmp_path, capsys):
    out = tmp_path / "run"
    interrupted_run(out)  # checkpoints at step 10 (older) and 12 (newest)
    (out / "checkpoint" / "model.safetensors").write_bytes(b"\x00" * 40)
    resumed = fit(cfg(out, resume=True), toy_model(), ToyData(), toy_loss)
    err = capsys.readouterr().err
    assert f"{out / 'checkpoint' / 'model.safetensors'}: unreadable model weights" in err
    assert f"resuming from the older checkpoint {out / 'checkpoint.prev'}" in err
    fit(cfg(tmp_path / "straight"), toy_model(), ToyData(), toy_loss)
    assert resumed["steps"] == 24
    assert_same_weights(out, tmp_path / "straight")
    # the bad checkpoint was dropped, not kept as the older one
    assert json.loads((out / "checkpoint.prev" / "state.json").read_text())["step"] == 20


@pytest.mark.parametrize("name, damage, expected", [
    ("state.json", b"{\"ste", "not a readable checkpoint state"),
    ("model.safetensors", b"garbage", "unreadable model weights"),
    ("optimizer.pt", b"PK\x03\x04 truncated", "unreadable optimiser state"),
])
def test_corrupt_checkpoint_files_are_named_in_one_line(tmp_path, name, damage, expected):
    out = tmp_path / "run"
    interrupted_run(out)
    for folder in ("checkpoint", "checkpoint.prev"):
        (out / folder / name).write_bytes(damage)
    with pytest.raises(CheckpointError) as err:
        fit(cfg(out, resume=True), toy_model(), ToyData(), toy_loss)
    message = str(err.value)
    assert f"{out / 'checkpoint' / name}: {expected}" in message and f"{out / 'checkpoint.prev' / name}: {expected}" in message
    assert "\n" not in message


def test_a_crash_while_rotating_leaves_a_loadable_checkpoint(tmp_path):
    out = tmp_path / "run"
    interrupted_run(out)
    os.replace(out / "checkpoint", tmp_path / "lost")  # a crash between the two renames of write_checkpoint
    resumed = fit(cfg(out, resume=True), toy_model(), ToyData(), toy_loss)
    assert resumed["steps"] == 24


# ---------------------------------------------------------------------------------------
# Item 7 and #23 item 6: the wall-time stop


def fake_clock(seconds_per_call):
    state = {"t": 0.0}

    def clock():
        state["t"] += seconds_per_call
        return state["t"]

    return clock


def test_max_minutes_stops_with_a_checkpoint_and_says_where_the_schedule_was(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(trainer, "clock", fake_clock(60.0))  # one minute per step
    summary = fit(cfg(tmp_path / "run", max_minutes=2.5, warmup_fraction=0.25), toy_model(), ToyData(), toy_loss)
    assert summary["stopped_early"] and summary["steps"] == 3 and summary["total_steps"] == 24
    assert json.loads((tmp_path / "run" / "checkpoint" / "state.json").read_text())["step"] == 3
    lr = 0.5 * lr_factor(3, 24, 6, 0.05)
    assert summary["final_lr"] == pytest.approx(lr)
    err = capsys.readouterr().err
    assert "train.max_minutes 2.5 may end this run before its 24-step schedule does (warm-up to the peak lr 0.5 over 6 steps" in err
    assert f"stopped at the train.max_minutes limit (2.5 min) at step 3 of 24 (12 %), learning rate {lr:.3g} (0.67x the peak), " \
           "still inside the warm-up" in err
    # without a limit nothing is said and the run ends on its schedule
    monkeypatch.setattr(trainer, "clock", fake_clock(60.0))
    full = fit(cfg(tmp_path / "full"), toy_model(), ToyData(), toy_loss)
    assert not full["stopped_early"] and full["steps"] == 24 and "max_minutes" not in capsys.readouterr().err


DDP_SCRIPT = textwrap.dedent(
    """
    import json, sys, torch.distributed as dist
    sys.path.insert(0, {tests!r})
    from test_faults_train import ToyData, cfg, fake_clock, toy_loss, toy_model
    from lwmnav.train import trainer
    rank = dist.get_rank() if dist.is_initialized() else int(__import__("os").environ["RANK"])
    # only rank 0 runs out of time (a slower machine); the ranks must still stop together
    trainer.clock = fake_clock(60.0 if rank == 0 else 1e-3)
    from tiny import fit
    summary = fit(cfg({out!r}, max_minutes=3.5), toy_model(), ToyData(), toy_loss)
    print(json.dumps({{"rank": dist.get_rank(), "steps": summary["steps"], "stopped_early": summary["stopped_early"]}}))
    dist.destroy_process_group()
    """
)


def test_the_wall_time_stop_is_agreed_by_every_rank(tmp_path):
    script = tmp_path / "ddp.py"
    script.write_text(DDP_SCRIPT.format(tests=str(Path(__file__).parent), out=str(tmp_path / "ddp")))
    torchrun = Path(sys.executable).with_name("torchrun")
    proc = subprocess.run([str(torchrun), "--standalone", "--nproc_per_node", "2", str(script)], capture_output=True, text=True,
                          timeout=300, env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    # Two ranks share the pipe: one's line can land before the other's newline, so read objects, not lines.
    results = sorted((json.loads(m) for m in re.findall(r'\{"rank"[^{}]*\}', proc.stdout)), key=lambda r: r["rank"])
    assert [r["rank"] for r in results] == [0, 1]
    assert results[0]["steps"] == results[1]["steps"] == 4 and all(r["stopped_early"] for r in results)
    assert json.loads((tmp_path / "ddp" / "summary.json").read_text())["steps"] == 4


# ---------------------------------------------------------------------------------------
# Item 14: intervals


@pytest.mark.parametrize("name", ["log_every", "checkpoint_every"])
def test_zero_intervals_are_config_errors(tmp_path, name):
    with pytest.raises(ConfigError, match=f"`train.{name}` must be ≥ 1"):
        cfg(tmp_path, **{name: 0})


# ---------------------------------------------------------------------------------------
# Items 2, 4, 14, 15 through the CLI


@pytest.fixture(scope="module")
def wm_data(tmp_path_factory):
    root = write_synthetic_dataset(tmp_path_factory.mktemp("cli") / "ds", num_trajectories=10, length=30, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(root), "--test-fraction", "0.2"]) == 0
    return root


TINY_WM = WM_FLAGS + ["--train.max-steps", "3"]


def test_cli_rerun_protection_and_a_corrupt_frame(wm_data, tmp_path, capsys):
    from lwmnav.data.dataset import NavDataset

    run = tmp_path / "run"
    base = ["train", "wm", "--data.dataset", str(wm_data), "--train.out", str(run), *TINY_WM]
    assert main(base) == 0
    capsys.readouterr()
    assert main(base) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"lwmnav: error: {run}: holds a run") and "--train.resume" in err and len(err.splitlines()) == 1
    assert main(base + ["--train.resume", "--train.max-steps", "5"]) == 2
    assert "train.max_steps: 3 → 5" in capsys.readouterr().err
    assert main(base + ["--train.resume"]) == 0  # a bare boolean flag is true
    assert main(base + ["--train.checkpoint-every", "0", "--train.overwrite"]) == 2
    assert "`train.checkpoint_every` must be ≥ 1 (steps). Got 0" in capsys.readouterr().err

    first = NavDataset(wm_data).labeled("train_a")[0]
    broken = first.image_path(2)
    original = broken.read_bytes()
    try:
        broken.write_bytes(original[:40])  # a truncated JPEG
        assert main(base + ["--train.overwrite", "--train.max-steps", "12"]) == 0
        err = capsys.readouterr().err
        assert f"warning: {broken}: unreadable frame, skipped" in err
        assert json.loads((run / "summary.json").read_text())["bad_frames"] >= 1
        assert main(base + ["--train.overwrite", "--train.max-steps", "12", "--train.bad-frame-budget", "0"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err[-1] == (f"lwmnav: error: {broken}: unreadable frame, past the budget of 0 skipped frames "
                           "(--train.bad-frame-budget); `lwmnav data check` lists the dataset's unreadable frames")
    finally:
        broken.write_bytes(original)


def test_cli_keeps_the_traceback_of_bugs_and_shows_it_for_input_errors_with_debug(monkeypatch, tmp_path, capsys):
    import lwmnav.train.wm as wm

    args = ["train", "wm", "--data.dataset", str(tmp_path), "--train.out", str(tmp_path / "run")]

    def bug(run):
        raise ValueError("an internal shape mismatch")

    monkeypatch.setattr(wm, "train_world_model", bug)
    with pytest.raises(ValueError, match="internal shape mismatch"):
        main(args)

    def input_error(run):
        raise LwmnavError(f"{tmp_path}/x.jpg: unreadable")

    monkeypatch.setattr(wm, "train_world_model", input_error)
    assert main(args) == 2
    assert capsys.readouterr().err == f"lwmnav: error: {tmp_path}/x.jpg: unreadable\n"
    with pytest.raises(LwmnavError):
        main(["--debug", *args])
    with pytest.raises(LwmnavError):
        main([*args, "--debug"])


# ---------------------------------------------------------------------------------------
# Item 16: progress in logs


def test_progress_outside_a_terminal_prints_a_few_plain_lines():
    log = io.StringIO()  # not a TTY
    bar = progress_bar(total=1000, desc="train wm", unit="step", file=log)
    assert isinstance(bar, ProgressLines)
    for _ in range(1000):
        bar.set_postfix(loss="0.1234")
        bar.update(1)
    bar.close()
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue() and len(lines) == 10  # every 10 %
    assert lines[0].startswith("train wm: 100/1000 step (10 %), ") and lines[0].endswith("loss=0.1234")
    assert lines[-1].startswith("train wm: 1000/1000 step (100 %)")

    now = {"t": 0.0}
    timed = ProgressLines(desc="convert", unit="file", file=(log := io.StringIO()), clock=lambda: now["t"])
    for _ in range(5):
        now["t"] += 7.0
        timed.update(1)  # no total: a line every 30 s
    timed.close()
    assert log.getvalue().splitlines() == ["convert: 5 file, 35 s, 0.14 file/s"]

    quiet = io.StringIO()
    for _ in progress_bar(range(50), desc="x", disable=True, file=quiet):
        pass
    assert quiet.getvalue() == ""


def test_training_output_has_no_carriage_returns(tmp_path, capsys):
    fit(cfg(tmp_path / "run"), toy_model(), ToyData(), toy_loss)
    err = capsys.readouterr().err
    assert "\r" not in err and "train: 24/24 step (100 %)" in err


# ---------------------------------------------------------------------------------------
# Item 17: the demo's wall-time caps


def test_demo_report_names_the_stages_their_cap_stopped():
    from lwmnav.pipeline import cap_lines

    training = {
        "encoder pretraining": ({"steps": 1100, "total_steps": 1100, "stopped_early": False}, 6.0),
        "world model": ({"steps": 386, "total_steps": 1300, "stopped_early": True}, 10.5),
        "BC": ({"steps": 150, "total_steps": 600, "stopped_early": True}, 5.0),
    }
    first = cap_lines(training, steps_only=False)[0]
    assert first.startswith("**Wall-time caps reached**: world model stopped at its 10.5-min cap after 386 of 1300 steps (30 %); "
                            "BC stopped at its 5-min cap after 150 of 600 steps (25 %).")
    assert "encoder" not in first and "--steps-only" in first
    uncapped = {k: ({**s, "stopped_early": False, "steps": s["total_steps"]}, m) for k, (s, m) in training.items()}
    assert cap_lines(uncapped, steps_only=False)[0] == "No training stage reached its wall-time cap: every one ran to its step count."
    assert "`--steps-only`: no wall-time caps" in cap_lines(uncapped, steps_only=True)[0]


def test_demo_steps_only_lifts_every_cap_and_refuses_a_capped_stage(tmp_path):
    from lwmnav.pipeline import Demo, DemoConfig

    demo = Demo(DemoConfig(out=str(tmp_path), steps_only=True))
    run = demo.run_config(None, {"train": {"out": str(tmp_path / "wm"), "max_minutes": 10.5}}, steps=1300)
    assert run["train"] == {"out": str(tmp_path / "wm"), "max_minutes": 0.0, "max_steps": 1300, "resume": False}
    capped = Demo(DemoConfig(out=str(tmp_path)))
    assert capped.run_config(None, {"train": {"out": str(tmp_path / "wm"), "max_minutes": 10.5}})["train"]["max_minutes"] == 10.5

    (tmp_path / "wm").mkdir()
    (tmp_path / "wm" / "summary.json").write_text(json.dumps({"steps": 386, "total_steps": 1300, "stopped_early": True}))
    with pytest.raises(ConfigError, match=r"wm: an earlier demo stopped this stage at its wall-time cap \(386 of 1300 steps\); "
                                          "--steps-only needs a fresh --out"):
        demo.trained("world model", tmp_path / "wm", 10.5, lambda: {})
    assert capped.trained("world model", tmp_path / "wm", 10.5, lambda: {})["steps"] == 386
    assert capped.training["world model"][1] == 10.5


# ---------------------------------------------------------------------------------------
# Issue #35, item 9: one process per run folder; a full disk ends in one line


def test_a_second_process_training_into_the_same_folder_is_refused_and_a_dead_holder_does_not_block(tmp_path):
    from lwmnav.train.run_folder import LOCK_FILE, RunLockedError

    out = tmp_path / "run"
    out.mkdir()
    # a live holder: this very process, as another `train` would be
    (out / LOCK_FILE).write_text(json.dumps({"pid": os.getpid(), "host": os.uname().nodename, "started": "earlier"}))
    with pytest.raises(RunLockedError, match=rf"another process is training into this folder \(pid {os.getpid()} on "):
        fit(cfg(out), toy_model(), ToyData(), toy_loss)
    assert not (out / "model.safetensors").exists() and (out / LOCK_FILE).exists()  # nothing written, the lock kept
    # a holder that died (its pid no longer runs) leaves a lock that is taken over, and released at the end
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True).stdout.strip()
    (out / LOCK_FILE).write_text(json.dumps({"pid": int(gone), "host": os.uname().nodename, "started": "earlier"}))
    summary = fit(cfg(out), toy_model(), ToyData(), toy_loss)
    assert summary["steps"] == 24 and not (out / LOCK_FILE).exists()


def test_a_lock_being_written_is_waited_for_and_a_takeover_never_removes_a_fresh_lock(tmp_path):
    from lwmnav.train import run_folder
    from lwmnav.train.run_folder import LOCK_FILE, run_lock

    out = tmp_path / "run"
    out.mkdir()
    # an empty lock file, just created: its writer is still at it (read again), and it stays empty (taken over)
    (out / LOCK_FILE).write_text("")
    started = time.monotonic()
    with run_lock(out):
        assert json.loads((out / LOCK_FILE).read_text())["pid"] == os.getpid()
    assert 1.5 < time.monotonic() - started < 10 and not (out / LOCK_FILE).exists()
    # the holder judged gone was replaced by a live one meanwhile: the live one's lock is put back
    fresh = {"pid": os.getpid(), "host": os.uname().nodename, "started": "now"}
    (out / LOCK_FILE).write_text(json.dumps(fresh))
    assert run_folder._remove_if(out / LOCK_FILE, {"pid": 1, "host": "gone"}) is False
    assert json.loads((out / LOCK_FILE).read_text()) == fresh
    assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]  # nothing left aside


def test_two_trains_started_at_once_into_one_folder_run_one(tmp_path):
    out = tmp_path / "run"
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_faults_train import ToyData, cfg, toy_loss, toy_model
        from lwmnav.train.run_folder import RunLockedError
        from tiny import fit
        from pathlib import Path
        # both processes start training together, and a training outlasts the other's start
        # however loaded the machine (a slow import must not let one finish before the other begins)
        Path({str(tmp_path)!r}, "ready-" + sys.argv[1]).touch()
        while len(list(Path({str(tmp_path)!r}).glob("ready-*"))) < 2:
            time.sleep(0.01)
        def slow_loss(model, batch):
            time.sleep(0.05)
            return toy_loss(model, batch)
        try:
            fit(cfg({str(out)!r}, epochs=10), toy_model(), ToyData(), slow_loss)
            print("trained")
        except RunLockedError as exc:
            print("refused:", exc)
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script, str(k)], stdout=subprocess.PIPE, text=True) for k in range(2)]
    results = sorted(p.communicate(timeout=300)[0].strip() for p in procs)
    assert results[1] == "trained" and results[0].startswith("refused:") and "another process is training" in results[0]


def test_a_full_disk_while_checkpointing_ends_in_one_line_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch, capsys):
    from lwmnav.train.trainer import CheckpointWriteError, read_checkpoint

    out = tmp_path / "run"
    real_save, calls = torch.save, []

    def failing_save(obj, path, *a, **kw):  # from the second checkpoint's optimizer file on, the disk is full
        calls.append(path)
        if len(calls) >= 2:
            Path(path).write_bytes(b"PK")  # torch's zip writer opens the file, then the disk fills up
            raise RuntimeError("[enforce fail at inline_container.cc:603] . PytorchStreamWriter failed writing file data/0: file write failed")
        return real_save(obj, path, *a, **kw)

    monkeypatch.setattr(trainer.torch, "save", failing_save)
    with pytest.raises(CheckpointWriteError) as info:
        fit(cfg(out), toy_model(), ToyData(), toy_loss)
    message = str(info.value)
    assert "\n" not in message and "optimizer.pt" in message and "MiB free" in message
    assert f"the last good checkpoint {out / 'checkpoint'} is kept" in message
    assert read_checkpoint(out / "checkpoint")["step"] == 5  # the first checkpoint, intact
    assert not list(out.glob(".checkpoint.*"))  # no half-written folder left behind
    assert not (out / run_folder.LOCK_FILE).exists()


def test_sigterm_ends_a_training_with_a_checkpoint_and_the_lock_given_back(tmp_path):
    from lwmnav.train.run_folder import LOCK_FILE

    out = tmp_path / "run"
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from pathlib import Path
        from test_faults_train import ToyData, cfg, toy_loss, toy_model
        from tiny import fit
        calls = {{"n": 0}}
        def slow_loss(model, batch):
            calls["n"] += 1
            if calls["n"] == 7:
                Path({str(tmp_path)!r}, "running").touch()  # 6 steps done, the next ones slow
            if calls["n"] >= 7:
                time.sleep(0.2)
            return toy_loss(model, batch)
        fit(cfg({str(out)!r}, epochs=20, checkpoint_every=1000), toy_model(), ToyData(), slow_loss)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    while not (tmp_path / "running").exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    assert (out / LOCK_FILE).is_file()
    proc.terminate()  # SIGTERM, as `kill` or a scheduler sends it
    _, err = proc.communicate(timeout=120)
    assert proc.returncode != 0 and "KeyboardInterrupt" in err
    step = json.loads((out / "checkpoint" / "state.json").read_text())["step"]
    assert 6 <= step < 160  # the steps done, though no checkpoint was due (checkpoint_every 1000)
    assert not (out / LOCK_FILE).exists()
    # and the run continues from there to the weights of an unbroken run
    fit(cfg(out, epochs=20, checkpoint_every=1000, resume=True), toy_model(), ToyData(), toy_loss)
    fit(cfg(tmp_path / "unbroken", epochs=20, checkpoint_every=1000), toy_model(), ToyData(), toy_loss)
    assert_same_weights(out, tmp_path / "unbroken")
