"""The event head end to end: `train wm` with contact flags → `eval wm` event metrics → the
contact-aware planner of `eval nav` (design.md §9)."""

import json

import numpy as np
import pytest
import torch

from lwmnav.cli import main
from lwmnav.config import ConfigError
from lwmnav.data.dataset import NavDataset, read_eval_samples
from lwmnav.data.loader import future_contacts
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.navigate.specs import build_navigator
from lwmnav.eval.wm_metrics import event_metrics
from test_wm_cli import TINY


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("events")
    data = write_synthetic_dataset(root / "ds", num_trajectories=24, length=40, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(data)]) == 0
    run = root / "wm"
    assert main(["train", "wm", "--config", "configs/wm/tiny-p.yaml", "--data.dataset", str(data), "--train.out", str(run),
                 "--train.max-steps", "6", *TINY]) == 0
    plain = root / "wm-plain"
    assert main(["train", "wm", "--data.dataset", str(data), "--train.out", str(plain), "--train.max-steps", "2", *TINY]) == 0
    return data, run, plain


def test_eval_wm_reports_the_event_head_on_the_samples_own_futures(trained, capsys):
    data, run, _ = trained
    assert main(["eval", "wm", "--checkpoint", str(run), "--dataset", str(data), "--stride", "4", "--gap-min", "2"]) == 0
    assert "Event head" in capsys.readouterr().out
    events = json.loads((run / "eval_wm.json").read_text())["metrics"]["events"]
    # the cases are every known step of every sample's own future, counted here independently
    samples, _ = read_eval_samples(data / "eval_samples_test_h8.json")
    trajs = NavDataset(data).poses_for_evaluation("test")
    cases = positives = 0
    for s in samples:
        traj = trajs.by_name(s.traj)
        contact, known = future_contacts(traj, s.t, 8)
        known &= np.arange(s.t + 1, s.t + 9) < len(traj)
        cases += int(known.sum())
        positives += int((np.cumsum(contact & known)[known] > 0).sum())
    assert (events["cases"], events["positives"]) == (cases, positives)
    assert positives > 0 and events["auroc"] is not None and 0.0 <= events["auroc"] <= 1.0
    assert events["by_sequence"]["cases"] == len(samples)
    # the same cases, scored on the own futures as meant
    intended = json.loads((run / "eval_wm.json").read_text())["metrics"]["events_intended"]
    assert (intended["cases"], intended["positives"]) == (cases, positives)


def test_the_event_head_can_learn_from_the_intended_motion(trained, tmp_path):
    from lwmnav.data.loader import ImageConfig, intended_waypoints
    from lwmnav.data.samples import WorldModelSamples

    data, _, _ = trained
    labeled = NavDataset(data).labeled("train_a")
    plain = WorldModelSamples(labeled, ImageConfig(size=(32, 32)), horizon=8, counterfactuals=2, events=True)
    meant = WorldModelSamples(labeled, ImageConfig(size=(32, 32)), horizon=8, counterfactuals=2, events=True,
                              event_sequence="intended", mirror=0.5)
    changed = 0
    for i in range(len(plain)):
        a, b = plain[i], meant[i]
        assert "event_waypoints" not in a and b["waypoints"].shape == a["waypoints"].shape
        own = b["waypoints"][0].numpy()
        expected = intended_waypoints(own, b["contact"].numpy(), b["contact_mask"].numpy())  # mirrored or not alike
        np.testing.assert_allclose(b["event_waypoints"].numpy(), expected, atol=1e-5)
        changed += not np.allclose(expected, own)
    assert changed > 0  # the synthetic data has contacts, and their steps are replaced
    with pytest.raises(ConfigError, match="event_sequence"):
        WorldModelSamples(labeled, ImageConfig(size=(32, 32)), horizon=8, events=True, event_sequence="commanded")
    run = tmp_path / "wm-intended"
    assert main(["train", "wm", "--config", "configs/wm/tiny-p.yaml", "--data.dataset", str(data), "--train.out", str(run),
                 "--train.max-steps", "3", "--loss.event-sequence", "intended", *TINY]) == 0
    assert json.loads((run / "summary.json").read_text())["steps"] == 3


def test_event_metrics_by_hand():
    # two samples' known steps: contact by step j, and p_j
    rows = [(np.array([False, False, True, True]), np.array([0.1, 0.2, 0.7, 0.9])),
            (np.array([False, False]), np.array([0.3, 0.6]))]
    m = event_metrics(rows)
    assert m["cases"] == 6 and m["positives"] == 2
    assert m["auroc"] == pytest.approx(1.0)  # every positive above every negative
    assert m["precision"] == pytest.approx(2 / 3) and m["recall"] == pytest.approx(1.0)  # 0.6 is a false alarm
    assert m["by_sequence"]["cases"] == 2 and m["by_sequence"]["positives"] == 1 and m["by_sequence"]["auroc"] == pytest.approx(1.0)
    inverted = event_metrics([(np.array([True, False]), np.array([0.1, 0.9]))])
    assert inverted["auroc"] == pytest.approx(0.0) and inverted["recall"] == pytest.approx(0.0)
    assert event_metrics([(np.array([False]), np.array([0.2]))])["auroc"] is None  # one class only: absent


def test_planner_spec_takes_a_contact_weight(trained):
    _, run, plain = trained
    name, nav = build_navigator(f"free=planner:{run}:contact_weight=0")
    assert name == "free" and nav.contact_weight == 0.0
    _, default = build_navigator(f"planner:{run}")
    assert default.contact_weight is None  # the model's own λ (tiny-p: 1.0)
    obs, goal = torch.randn(3, 32, 32), torch.randn(3, 32, 32)
    by_c = nav.model.plan(obs, goal, nav.candidates, contact_weight=0.0)
    c = nav.model.score(obs, goal, nav.candidates)
    assert by_c.scores.equal(c)
    aware = nav.model.plan(obs, goal, nav.candidates)
    c2, p = nav.model.score_events(obs, goal, nav.candidates)
    torch.testing.assert_close(aware.scores, c2 + 1.0 * torch.log1p(1e-3 - p))
    with pytest.raises(ConfigError, match="no event head|has none"):
        build_navigator(f"planner:{plain}:contact_weight=1")
    with pytest.raises(ConfigError, match="contact_weight must be"):
        build_navigator(f"planner:{run}:contact_weight=-2")
