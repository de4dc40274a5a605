import json

import numpy as np

from lwmnav.actions import ActionTokenizer, CandidateSet
from lwmnav.cli import main
from lwmnav.data.synthetic import write_synthetic_dataset


def test_actions_fit_cli_writes_artefacts_and_measurements(tmp_path, capsys):
    data = write_synthetic_dataset(tmp_path / "ds", num_trajectories=12, length=90, seed=3)
    out = tmp_path / "vocab"
    argv = ["actions", "fit", "--dataset", str(data), "--out", str(out), "--horizon", "30", "--stride", "2"]
    assert main(argv) == 0
    assert "64 candidates and tokens" in capsys.readouterr().out
    cands = CandidateSet.load(out / "candidates.safetensors")
    tok = ActionTokenizer.load(out / "tokenizer.safetensors")
    assert cands.sequences.shape == (64, 30, 3) and tok.centres.shape == (64, 2)
    stats = json.loads((out / "vocabulary.json").read_text())
    assert stats["token_covering_radius_m"] >= stats["token_centre_spacing_m"] / 2 > 0
    # synthetic steps are 0.2 m: a 30-step candidate ends at most 6 m away
    assert 0 < stats["candidate_final_displacement_m"]["max"] <= 6.0 + 1e-6
    # test paths that turn further than any half-A path leave the vocabulary (see ActionTokenizer.encode)
    assert stats["test_roundtrip_max_error_m"]["median"] < 0.05
    # same seed, same artefacts
    assert main(argv[:5] + [str(tmp_path / "again")] + argv[6:]) == 0
    np.testing.assert_array_equal(CandidateSet.load(tmp_path / "again" / "candidates.safetensors").sequences, cands.sequences)


def test_actions_fit_needs_long_enough_trajectories(tmp_path, capsys):
    data = write_synthetic_dataset(tmp_path / "ds", num_trajectories=6, length=10)
    assert main(["actions", "fit", "--dataset", str(data), "--out", str(tmp_path / "v")]) == 2
    assert "no trajectory longer than the horizon (63 keyframes)" in capsys.readouterr().err
