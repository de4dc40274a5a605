"""GRPO inside the world model: advantages, objective, KL, learning signal, resume."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from lwmnav.cli import main
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.models.world_model import WorldModelOutput
from lwmnav.train.grpo import GRPOConfig, GRPOObjective, clipped_objective, group_advantages, k3_kl

from test_policy import POLICY_TINY, WM_TINY, tiny_policy


def test_group_advantages_are_standardised_per_group():
    rewards = torch.tensor([[1.0, 2.0, 3.0, 6.0], [-5.0, 0.0, 0.5, 0.5], [2.0, 2.0, 2.0, 2.0]])
    a = group_advantages(rewards)
    torch.testing.assert_close(a[:2].mean(1), torch.zeros(2), atol=1e-6, rtol=0)
    torch.testing.assert_close(a[:2].std(1, unbiased=False), torch.ones(2), atol=1e-4, rtol=0)
    assert torch.equal(a[2], torch.zeros(4))  # equal rewards: no preference, no NaN


def test_clipped_objective():
    adv = torch.tensor([1.0, -2.0, 0.5])
    inside = torch.tensor([0.9, 1.15, 1.0])
    torch.testing.assert_close(clipped_objective(inside, adv, 0.2), (inside * adv).mean())
    outside = torch.tensor([1.5, 0.5, 1.0])
    # positive advantage: gains capped at 1+ε; negative advantage: the ratio's drop is capped at 1−ε
    expected = torch.tensor([1.2 * 1.0, 0.8 * -2.0, 0.5]).mean()
    torch.testing.assert_close(clipped_objective(outside, adv, 0.2), expected)


def test_k3_kl():
    lp = torch.log(torch.tensor([[0.5, 0.2], [0.9, 0.1]]))
    mask = torch.tensor([[True, True], [True, False]])
    assert k3_kl(lp, lp, mask) == 0
    ref = torch.log(torch.tensor([[0.25, 0.4], [0.3, 0.9]]))
    kl = k3_kl(lp, ref, mask)
    d = (ref - lp)[mask]
    torch.testing.assert_close(kl, (torch.exp(d) - d - 1).mean())
    assert kl > 0


class PreferTokenReward(torch.nn.Module):
    """A reward model whose compatibility at step j is −‖w_j − c_k‖: one token k is best."""

    def __init__(self, target_xy):
        super().__init__()
        self.cfg = SimpleNamespace(horizon=6)
        self.target = torch.as_tensor(target_xy).float()

    def forward(self, obs, goal, waypoints):
        return WorldModelOutput(-torch.linalg.norm(waypoints[..., :2] - self.target, dim=-1))

    def selection_scores(self, obs, goal, waypoints):  # what GRPO rewards, as WorldModel.selection_scores
        return self(obs, goal, waypoints).scores


def test_policy_learns_a_preferred_token_with_beta_zero():
    import copy

    policy = tiny_policy(horizon=6)
    k = 3
    objective = GRPOObjective(policy, PreferTokenReward(policy.centres[k]), copy.deepcopy(policy), GRPOConfig(group_size=8, kl_beta=0.0), seed=0)
    obs, goal = torch.randn(4, 3, 32, 32), torch.randn(4, 3, 32, 32)

    def p_first_is_k():
        with torch.no_grad():
            logits = policy._allowed(policy(obs, goal, torch.full((4, 1), policy.start))[:, -1], 0)
            return float(torch.softmax(logits, -1)[:, k].mean())

    before = p_first_is_k()
    opt = torch.optim.Adam(policy.parameters(), lr=1e-2)
    rewards = []
    for step in range(12):
        loss, m = objective.loss({"obs": obs, "goal": goal, "index": torch.arange(4) + 4 * step})
        opt.zero_grad()
        loss.backward()
        opt.step()
        rewards.append(m["reward"])
        assert m["clip_fraction"] == 0.0 and m["kl"] >= 0
    after = p_first_is_k()
    assert after > before + 0.3, (before, after)
    assert np.mean(rewards[-3:]) > np.mean(rewards[:3])


def test_kl_term_pulls_towards_reference():
    import copy

    policy = tiny_policy(horizon=6)
    reference = copy.deepcopy(policy)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.05 * torch.randn_like(p))
    obs, goal = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32)
    batch = {"obs": obs, "goal": goal, "index": torch.arange(2)}
    loss0, m0 = GRPOObjective(policy, PreferTokenReward(policy.centres[0]), reference, GRPOConfig(group_size=4, kl_beta=0.0), 0).loss(batch)
    loss1, m1 = GRPOObjective(policy, PreferTokenReward(policy.centres[0]), reference, GRPOConfig(group_size=4, kl_beta=1.0), 0).loss(batch)
    assert m0["kl"] == pytest.approx(m1["kl"]) and m1["kl"] > 0
    torch.testing.assert_close(loss1 - loss0, torch.tensor(m1["kl"]), atol=1e-5, rtol=1e-4)


@pytest.fixture(scope="module")
def policy_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("grpo")
    data = write_synthetic_dataset(root / "ds", num_trajectories=24, length=40, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(data)]) == 0
    wm = root / "wm"
    assert main(["train", "wm", "--config", "configs/wm/tiny-p.yaml", "--data.dataset", str(data), "--train.out", str(wm),
                 "--train.max-steps", "3", *WM_TINY]) == 0
    labels = root / "labels.safetensors"
    assert main(["label", "--world-model", str(wm), "--dataset", str(data), "--source", "true_poses", "--gap-min", "2", "--stride", "3",
                 "--stop", "true", "--out", str(labels)]) == 0
    assert json.loads(labels.with_suffix(".json").read_text())["stop_labels"] > 0  # true goals within 1 m: STOP
    # the preset's policy answers STOP, so its GRPO reward reads the world model's arrival rule
    assert main(["calibrate", "arrival", "--run", str(wm), "--dataset", str(data), "--max-pairs", "200"]) == 0
    policy = root / "policy"
    assert main(["train", "policy", "--config", "configs/policy/lwm-tiny.yaml", "--data.labels", str(labels), "--data.dataset", str(data),
                 "--train.out", str(policy), "--train.max-steps", "3", *POLICY_TINY]) == 0
    return data, wm, policy


def _grpo_args(data, wm, policy, out, steps, *extra):
    return ["train", "grpo", "--policy", str(policy), "--reward-model", str(wm), "--data.dataset", str(data), "--data.gap-min", "2",
            "--data.gap-max", "8", "--data.stride", "3", "--grpo.group-size", "4", "--train.batch-size", "2", "--train.workers", "0",
            "--train.lr", "1e-3", "--train.max-steps", str(steps), "--train.out", str(out), "--eval.samples", "6", *extra]


def test_grpo_cli_runs_logs_and_resumes_identically(policy_run, tmp_path, capsys, monkeypatch):
    from lwmnav.train.policy import load_policy, load_policy_run

    data, wm, policy = policy_run
    straight = tmp_path / "straight"
    assert main(_grpo_args(data, wm, policy, straight, 4, "--train.eval-every", "2")) == 0
    out = capsys.readouterr().out
    assert "4/4 steps" in out and "true PE on 6 test samples" in out
    history = json.loads((straight / "eval_history.json").read_text())
    assert [h["step"] for h in history] == [0, 2, 4] and all(h["true_pe"] > 0 for h in history)
    assert load_policy_run(straight).cfg == load_policy(policy).cfg  # the result is a policy run like any other
    # interrupted after the checkpoint at step 2, then resumed: the same weights as 4 straight
    import lwmnav.train.grpo as grpo_mod

    real_call, calls = grpo_mod.GRPOObjective.loss, {"n": 0}

    def crash_at_step_4(self, batch):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return real_call(self, batch)

    split = tmp_path / "split"
    monkeypatch.setattr(grpo_mod.GRPOObjective, "loss", crash_at_step_4)
    with pytest.raises(KeyboardInterrupt):
        main(_grpo_args(data, wm, policy, split, 4, "--train.checkpoint-every", "2", "--train.eval-every", "2"))
    monkeypatch.setattr(grpo_mod.GRPOObjective, "loss", real_call)
    # the interruption saved its 3 steps; the checkpoint of step 2 is kept as the older one
    assert json.loads((split / "checkpoint" / "state.json").read_text())["step"] == 3
    assert json.loads((split / "checkpoint.prev" / "state.json").read_text())["step"] == 2
    assert main(_grpo_args(data, wm, policy, split, 4, "--train.eval-every", "2", "--train.resume", "true")) == 0
    assert [h["step"] for h in json.loads((split / "eval_history.json").read_text())] == [0, 2, 4]
    a, b = load_policy(straight), load_policy(split)
    for (name, p), q in zip(a.state_dict().items(), b.state_dict().values()):
        torch.testing.assert_close(p, q, msg=name)
    before = load_policy(policy)
    assert any(not torch.equal(p, q) for p, q in zip(before.state_dict().values(), a.state_dict().values()))


def test_grpo_report_figure_and_table(policy_run, tmp_path, capsys):
    data, wm, policy = policy_run
    grpo = tmp_path / "grpo"
    assert main(_grpo_args(data, wm, policy, grpo, 3, "--train.log-every", "1")) == 0
    for run in (policy, grpo):
        assert main(["eval", "policy", "--checkpoint", str(run), "--dataset", str(data), "--horizon", "8", "--gap-min", "2", "--stride", "4"]) == 0
    capsys.readouterr()
    assert main(["report", "grpo", "--runs", f"true labels={policy}:{grpo}", "--out", str(tmp_path / "fig")]) == 0
    table = capsys.readouterr().out
    rows = json.loads((tmp_path / "fig" / "grpo.json").read_text())
    before = json.loads((policy / "eval_policy.json").read_text())["metrics"]["pe"]
    assert rows["true labels"]["pe_before"] == before and f"| true labels | {before:.3f} |" in table
    from lwmnav.report import tensorboard_scalars

    _, kl = tensorboard_scalars(grpo, ["train/kl"])["train/kl"]
    assert rows["true labels"]["kl_last"] == pytest.approx(float(np.mean(kl[-3:])))
    lo, hi = rows["true labels"]["kl_second_half_range"]
    assert 0 <= lo <= hi and f"{rows['true labels']['kl_last']:.2f} |" in table
    png = tmp_path / "fig" / "grpo.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["report", "grpo", "--runs", "broken", "--out", str(tmp_path / "x")]) == 2
    assert "NAME=INITIAL_RUN:GRPO_RUN" in capsys.readouterr().err
