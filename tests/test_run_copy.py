"""`lwmnav runs copy`: a run folder copied with the paths it records rewritten."""

import json
import os
import socket
from pathlib import Path

import pytest
import yaml

from lwmnav.cli import main
from lwmnav.run_copy import RunCopyError, copy_run, parse_renames, rewrite_paths


def make_run(folder: Path, finished: bool) -> Path:
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(yaml.safe_dump({
        "data": {"dataset": "runs/ship/demo/data"},
        "model": {"encoder": {"weights": "runs/ship/enc-s1/encoder.safetensors"}},
        "train": {"out": str(folder), "seed": 1}}))
    (folder / "model.safetensors").write_bytes(b"\x00weights")
    (folder / "eval_wm.md").write_text(f"checkpoint `{folder}`, dataset runs/ship/demo/data, not runs/ship2/data\n")
    (folder / ".lock").write_text(json.dumps({"pid": 2 ** 22 + 12345, "host": socket.gethostname()}))  # a dead holder
    (folder / "tb").mkdir()
    (folder / "tb" / "events").write_bytes(b"e")
    for name in ("checkpoint", "checkpoint.prev"):
        (folder / name).mkdir()
        (folder / name / "state.json").write_text(json.dumps({"step": 500}))
    if finished:
        (folder / "summary.json").write_text(json.dumps({"steps": 1300, "out": str(folder)}))
    return folder


def test_rewrite_paths_matches_whole_folders_only():
    text = "a: runs/ship/enc\nb: runs/ship2/enc\nc: xruns/ship/enc\nd: 'runs/ship'\ne: /abs/runs/ship/x\n"
    out, n = rewrite_paths(text, [("runs/ship", "runs/next")])
    assert out == "a: runs/next/enc\nb: runs/ship2/enc\nc: xruns/ship/enc\nd: 'runs/next'\ne: /abs/runs/ship/x\n" and n == 2
    # the folder's absolute form is rewritten too (a run trained with an absolute --train.out)
    absolute = str(Path("runs/ship").resolve())
    assert rewrite_paths(f"out: {absolute}/wm\n", [("runs/ship", "runs/next")]) == ("out: runs/next/wm\n", 1)
    assert rewrite_paths("out: runs/ship/wm\n", [(absolute, "runs/next")]) == ("out: runs/next/wm\n", 1)  # and the other way


def test_a_finished_run_is_copied_without_its_checkpoints_and_names_the_copy(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    src = make_run(Path("runs/ship/wm-s1"), finished=True)
    code = main(["runs", "copy", str(src), "runs/demo/wm", "--rename", "runs/ship/enc-s1=runs/demo/encoder", "--skip", "tb"])
    assert code == 0
    dst = Path("runs/demo/wm")
    assert sorted(p.name for p in dst.iterdir()) == ["config.yaml", "eval_wm.md", "model.safetensors", "summary.json"]
    config = yaml.safe_load((dst / "config.yaml").read_text())
    assert config["train"]["out"] == "runs/demo/wm"
    assert config["model"]["encoder"]["weights"] == "runs/demo/encoder/encoder.safetensors"
    assert config["data"]["dataset"] == "runs/ship/demo/data"  # not renamed: its own folder and --rename's only
    assert json.loads((dst / "summary.json").read_text())["out"] == "runs/demo/wm"
    assert (dst / "eval_wm.md").read_text() == "checkpoint `runs/demo/wm`, dataset runs/ship/demo/data, not runs/ship2/data\n"
    assert (dst / "model.safetensors").read_bytes() == b"\x00weights"
    out = capsys.readouterr().out
    assert "path mentions rewritten (config.yaml 2, eval_wm.md 1, summary.json 1)" in out
    assert "left out: .lock, checkpoint, checkpoint.prev, tb" in out
    assert (src / "checkpoint" / "state.json").is_file()  # the source is untouched
    assert (dst.stat().st_mode & 0o777) == (src.stat().st_mode & 0o777)  # not the temporary folder's private mode


def test_an_unfinished_run_keeps_its_newest_checkpoint_and_a_prefix_renames_everything_under_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    src = make_run(Path("carried/enc-s1"), finished=False)
    (src / "config.yaml").write_text((src / "config.yaml").read_text().replace("carried/enc-s1", "runs/ship/enc-s1"))
    report = copy_run(src, "runs/next/enc-s1", parse_renames(["runs/ship=runs/next"]))
    dst = Path("runs/next/enc-s1")
    assert json.loads((dst / "checkpoint" / "state.json").read_text()) == {"step": 500}
    assert not (dst / "checkpoint.prev").exists() and not (dst / ".lock").exists() and (dst / "tb" / "events").is_file()
    config = yaml.safe_load((dst / "config.yaml").read_text())
    assert config["train"]["out"] == "runs/next/enc-s1" and config["data"]["dataset"] == "runs/next/demo/data"
    assert report.rewritten["config.yaml"] == 3
    # --keep-paths copies the text as it is (carrying a run to be restored under its old name)
    copy_run(src, "kept", keep_paths=True)
    assert Path("kept/config.yaml").read_text() == (src / "config.yaml").read_text()


def test_refusals_name_the_folder_and_leave_the_destination_as_it_was(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    src = make_run(Path("runs/a"), finished=True)
    with pytest.raises(RunCopyError, match="runs/b: not a run folder"):
        copy_run("runs/b", "runs/c")
    Path("runs/c").mkdir()
    (Path("runs/c") / "keep.txt").write_text("mine")
    with pytest.raises(RunCopyError, match="runs/c: exists; pass --overwrite"):
        copy_run(src, "runs/c")
    assert (Path("runs/c") / "keep.txt").read_text() == "mine"
    with pytest.raises(RunCopyError, match="into its own source"):
        copy_run(src, "runs/a/inner")
    with pytest.raises(RunCopyError, match="expected OLD=NEW"):
        parse_renames(["runs/ship"])
    (src / ".lock").write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname()}))
    with pytest.raises(RunCopyError, match=f"a process is training into it \\(pid {os.getpid()}"):
        copy_run(src, "runs/d")
    (src / ".lock").unlink()
    copy_run(src, "runs/c", overwrite=True)
    assert sorted(p.name for p in Path("runs/c").iterdir()) == ["config.yaml", "eval_wm.md", "model.safetensors", "summary.json", "tb"]
    assert not [p for p in Path("runs").iterdir() if p.name.startswith(".")]  # no temporary folder left behind
