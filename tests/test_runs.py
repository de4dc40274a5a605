"""RunDir: one owner of a run folder's layout, configs, image preparation and artefacts."""

import numpy as np
import pytest

from lwmnav.actions import CandidateSet
from lwmnav.cli import main
from lwmnav.config import from_dict, save_config
from lwmnav.data.loader import ImageConfig
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.errors import LwmnavError
from lwmnav.navigate.specs import build_navigator
from lwmnav.models.baselines.bc import BCConfig, ContextEncoderConfig
from lwmnav.models.encoders import EncoderConfig
from lwmnav.runs import NotARunError, RunDir, image_preparation
from lwmnav.train import baselines
from lwmnav.train.baselines import BCTrainRun, ActionDataConfig, load_baseline, train_bc
from lwmnav.train.trainer import TrainConfig

pytestmark = pytest.mark.usefixtures("one_thread")

SIZE = 32
CROP = 4 / 3


def test_paths_are_the_layout_old_run_folders_have(tmp_path):
    run = RunDir(tmp_path)
    assert run.config_file == tmp_path / "config.yaml"
    assert run.model_file == tmp_path / "model.safetensors"
    assert run.summary_file == tmp_path / "summary.json"
    assert run.checkpoint_dir == tmp_path / "checkpoint"
    assert run.previous_checkpoint_dir == tmp_path / "checkpoint.prev"
    assert run.eval_history_file == tmp_path / "eval_history.json"
    assert run.tensorboard_dir == tmp_path / "tb"
    assert run.candidates_file == tmp_path / "candidates.safetensors"
    assert run.tokenizer_file == tmp_path / "tokenizer.safetensors"
    assert run.vocabulary_file == tmp_path / "vocabulary.json"
    assert run.encoder_file == tmp_path / "encoder.safetensors"
    assert run.eval_file("wm") == tmp_path / "eval_wm.json"
    assert run.labels_file("train_b") == tmp_path / "labels_train_b.safetensors"
    families = {k: run.model_config_file(k).name for k in ("world_model", "wm_baseline", "policy", "baseline", "encoder")}
    assert families == {"world_model": "world_model.yaml", "wm_baseline": "wm_baseline.yaml", "policy": "policy.yaml",
                        "baseline": "baseline.yaml", "encoder": "encoder.yaml"}


def test_what_the_folder_holds(tmp_path):
    run = RunDir(tmp_path)
    assert run.run_files() == [] and not run.has_checkpoint() and run.summary() is None and run.eval_files() == []
    # the older checkpoint alone is enough to resume from
    (tmp_path / "checkpoint.prev").mkdir()
    (tmp_path / "checkpoint.prev" / "state.json").write_text('{"step": 4}')
    (tmp_path / "summary.json").write_text('{"steps": 4}')
    (tmp_path / "eval_wm.json").write_text("{}")
    assert run.has_checkpoint() and run.summary() == {"steps": 4}
    assert run.run_files() == ["checkpoint.prev", "summary.json"]
    assert run.eval_files() == [tmp_path / "eval_wm.json"]
    # a checkpoint folder without its state is not one
    (tmp_path / "checkpoint.prev" / "state.json").unlink()
    assert not run.has_checkpoint()


def test_image_preparation_reads_zero_as_no_crop():
    assert image_preparation(SIZE, 0.0) == ImageConfig(size=(SIZE, SIZE), crop_aspect=None)
    assert image_preparation(SIZE, None) == ImageConfig(size=(SIZE, SIZE), crop_aspect=None)
    assert image_preparation(SIZE, CROP) == ImageConfig(size=(SIZE, SIZE), crop_aspect=CROP)


@pytest.fixture(scope="module")
def bc_run(tmp_path_factory):
    """A 2-step BC run trained with a 4/3 crop, and the samples training read."""
    data = write_synthetic_dataset(tmp_path_factory.mktemp("runs") / "ds", num_trajectories=8, length=30, image_size=(SIZE, SIZE))
    context = ContextEncoderConfig(encoder=EncoderConfig(image_size=SIZE, width=32, depth=1, heads=2), width=32, layers=1, heads=2, ffn=64)
    out = tmp_path_factory.mktemp("runs") / "bc"
    run = BCTrainRun(data=ActionDataConfig(dataset=str(data), crop_aspect=CROP), model=BCConfig(context=context, hidden=64),
                     train=TrainConfig(out=str(out), max_steps=2, batch_size=4, workers=0, checkpoint_every=100))
    seen = {}
    real = baselines.train

    def spy(cfg, model, dataset, **kw):
        seen["samples"] = dataset
        return real(cfg, model, dataset, **kw)

    baselines.train = spy
    try:
        train_bc(run)
    finally:
        baselines.train = real
    return out, run, seen["samples"]


def test_run_config_loads_as_trained(bc_run):
    out, run, _ = bc_run
    folder = RunDir(out)
    assert from_dict(BCTrainRun, folder.config()) == run
    assert folder.model_kind("policy", "baseline") == "baseline"
    assert folder.model_config("baseline")["kind"] == "bc"
    assert folder.summary()["steps"] == 2 and folder.has_checkpoint()


def test_image_preparation_is_what_training_used(bc_run):
    out, _, samples = bc_run
    size = load_baseline(out).image_size
    assert samples.image == RunDir(out).image(size) == ImageConfig(size=(SIZE, SIZE), crop_aspect=CROP)
    # and what closed-loop evaluation prepares camera images with
    _, navigator = build_navigator(f"bc:{out}")
    assert navigator.crop_aspect == CROP


def test_a_run_trained_without_crop_and_a_hand_saved_model_prepare_none(tmp_path):
    save_config({"data": {"dataset": "somewhere", "crop_aspect": 0.0}}, tmp_path / "config.yaml")
    assert RunDir(tmp_path).image(SIZE).crop_aspect is None
    assert RunDir(tmp_path / "no-config").image(SIZE) == ImageConfig(size=(SIZE, SIZE))


def test_a_foreign_folder_is_refused_by_name(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("not a run")
    foreign = RunDir(tmp_path)
    with pytest.raises(NotARunError, match=r"config\.yaml: missing; .* is not a run folder"):
        foreign.config()
    with pytest.raises(NotARunError, match=r"not a world-model run folder \(no world_model\.yaml or wm_baseline\.yaml\)"):
        foreign.model_kind("world_model", "wm_baseline", what="a world-model")
    with pytest.raises(NotARunError, match=r"not a BC/NoMaD run folder \(no baseline\.yaml\)"):
        load_baseline(tmp_path)
    with pytest.raises(NotARunError, match=r"candidates\.safetensors: the run's candidate set is missing"):
        foreign.candidates()
    # a project error: the command line says it in one line, without a traceback
    assert issubclass(NotARunError, LwmnavError) and issubclass(NotARunError, FileNotFoundError)
    assert main(["eval", "wm", "--checkpoint", str(tmp_path), "--dataset", str(tmp_path)]) != 0
    err = capsys.readouterr().err
    assert "not a world-model run folder" in err and "Traceback" not in err


def test_candidates_load_from_the_run(tmp_path):
    CandidateSet(np.zeros((4, 3, 3))).save(tmp_path / "candidates.safetensors")
    assert RunDir(tmp_path).candidates().sequences.shape == (4, 3, 3)
