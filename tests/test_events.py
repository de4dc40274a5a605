"""Contact events (design.md §9): the event head's targets and loss, contact-aware selection."""

import math

import pytest
import torch

from lwmnav.models.encoders import EncoderConfig
from lwmnav.models.events import CONTACT_EPS, contact_aware, contact_probability, event_loss, event_targets
from lwmnav.models.world_model import WorldModel, WorldModelConfig


def tiny_events(goal_prompting="early_fusion", contact_weight=1.0):
    torch.manual_seed(0)
    enc = EncoderConfig(kind="conv", image_size=32, patch_size=8, width=32, depth=1, heads=2)
    return WorldModel(WorldModelConfig(encoder=enc, goal_prompting=goal_prompting, width=32, horizon=6, predictor_layers=2,
                                       discriminator_layers=1, heads=2, ffn=64, action_hidden=32, event_head=True,
                                       contact_weight=contact_weight))


def test_event_targets_stop_at_the_first_contact_and_the_sequence_end():
    contact = torch.tensor([[False, False, True, False, True, False]])
    mask = torch.tensor([[True, True, True, True, True, False]])
    target, known = event_targets(contact, mask)
    assert target.tolist() == [[0, 0, 1, 0, 1, 0]]
    # known up to and including the first contact, never past the trajectory's end
    assert known.tolist() == [[True, True, True, False, False, False]]
    clear = torch.zeros(1, 6, dtype=torch.bool)
    assert event_targets(clear, mask)[1].tolist() == mask.tolist()


def test_contact_probability_is_cumulative_and_matches_the_hazards():
    logits = torch.tensor([[-2.0, 0.0, 1.0, -5.0]])
    p = contact_probability(logits)
    h = torch.sigmoid(logits)[0]
    expected = [1 - math.prod(1 - float(h[k]) for k in range(j + 1)) for j in range(4)]
    torch.testing.assert_close(p[0], torch.tensor(expected), atol=1e-6, rtol=1e-6)
    assert (p[0, 1:] >= p[0, :-1]).all()


def test_event_loss_falls_on_a_tiny_batch():
    model = tiny_events().train()
    obs, goal = torch.randn(4, 3, 32, 32), torch.randn(4, 3, 32, 32)
    wp = torch.randn(4, 3, 6, 3)
    contact = torch.tensor([[0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 1, 1]], dtype=torch.bool)
    mask = torch.ones(4, 6, dtype=torch.bool)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        hazards = model(obs, goal, wp, with_events=True).events
        loss = event_loss(hazards[:, 0], contact, mask)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.2 * losses[0]
    model.eval()
    _, p = model.score_events(obs, goal, wp[:, :, :, :].reshape(4, 3, 6, 3))
    # the memorised batch: the sequences that hit by step 3 are far likelier to hit than the clear one
    assert float(p[0, 0, 2]) > 0.8 and float(p[2, 0, 0]) > 0.8 and float(p[1, 0, -1]) < 0.2


def test_forward_with_events_shapes_for_several_goals():
    for prompting in ("none", "early_fusion"):
        model = tiny_events(prompting).eval()
        obs, goals, wp = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 3, 32, 32), torch.randn(2, 4, 6, 3)
        c, pose, hazards = model(obs, goals, wp, with_events=True)
        assert c.shape == hazards.shape == (2, 3, 4, 6) and pose is None
        torch.testing.assert_close(c, model(obs, goals, wp).scores)
        assert model(obs, goals, wp).events is None
        # one goal at a time gives the same hazards
        single = model(obs, goals[:, 1], wp, with_events=True).events
        torch.testing.assert_close(hazards[:, 1], single, atol=1e-5, rtol=1e-5)


def test_selection_never_picks_a_certain_collision_over_an_equal_clear_step():
    c = torch.tensor([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]])
    p = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])  # candidate 0 hits at its last step
    chosen = int(torch.argmax(contact_aware(c, p, 1.0)))
    assert divmod(chosen, 3) == (1, 2)
    assert int(torch.argmax(contact_aware(c, p, 0.0))) == 2  # λ = 0 is the compatibility planner (first max)
    # a certain collision costs λ·log(1/ε)
    torch.testing.assert_close(contact_aware(c, p, 2.0)[0, 2], c[0, 2] + 2.0 * math.log(CONTACT_EPS), atol=1e-4, rtol=1e-5)


def test_plan_uses_the_event_head_and_contact_weight():
    model = tiny_events().eval()
    obs, goal = torch.randn(3, 32, 32), torch.randn(3, 32, 32)
    cands = torch.randn(8, 6, 3)
    with torch.no_grad():
        model.head.weight.zero_()
        model.head.bias.zero_()  # every step equally compatible: only the risk decides
    c, p = model.score_events(obs, goal, cands)
    assert torch.all(c == 0)
    plan = model.plan(obs, goal, cands)
    assert p[plan.index, plan.step] == p.min()
    # λ = 0 falls back to compatibility alone (ties: the first step)
    assert (model.plan(obs, goal, cands, contact_weight=0.0).index, model.plan(obs, goal, cands, contact_weight=0.0).step) == (0, 0)


def test_event_head_config_pairs_with_its_loss(tmp_path):
    from lwmnav.config import ConfigError
    from lwmnav.train.trainer import TrainConfig
    from lwmnav.train.wm import WMDataConfig, WMLossConfig, WMTrainRun

    data = tmp_path / "data"
    data.mkdir()
    with pytest.raises(ConfigError, match="event_weight"):
        WMTrainRun(data=WMDataConfig(dataset=str(data)), model=WorldModelConfig(event_head=True),
                   loss=WMLossConfig(event_weight=0.0), train=TrainConfig(out=str(tmp_path / "run")))
    with pytest.raises(ConfigError, match="contact_weight"):
        WorldModelConfig(contact_weight=-1.0)


def test_grpo_reward_subtracts_the_contact_risk_at_the_last_step():
    from lwmnav.train.grpo import GRPOObjective

    model = tiny_events().eval()
    obs, goal = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32)
    wp = torch.randn(2, 3, 4, 3)  # 3 sequences of 4 steps each, shorter than the horizon 6
    lengths = torch.tensor([[4, 2, 1], [3, 4, 4]])
    loss = GRPOObjective(torch.nn.Identity(), model, reference=torch.nn.Identity(), cfg=None, seed=0)
    rewards = loss.rewards(obs, goal, wp, lengths)
    padded = torch.cat([wp, wp[:, :, -1:].expand(-1, -1, 2, -1)], dim=2)
    c, p = model.score_events(obs, goal, padded)
    expected = contact_aware(c, p, 1.0).gather(2, (lengths - 1)[..., None])[..., 0]
    torch.testing.assert_close(rewards, expected, atol=1e-5, rtol=1e-5)
    model.cfg.contact_weight = 0.0
    torch.testing.assert_close(loss.rewards(obs, goal, wp, lengths), c.gather(2, (lengths - 1)[..., None])[..., 0], atol=1e-5, rtol=1e-5)


def test_intended_waypoints_carry_the_motion_before_a_contact_through_it():
    import numpy as np

    from lwmnav.data.loader import intended_waypoints

    # straight at 0.2 m a step, blocked by a wall after 0.5 m (the realised steps stop short)
    realised = np.array([[0.2, 0, 0], [0.4, 0, 0], [0.5, 0, 0], [0.5, 0, 0], [0.5, 0.1, 0]])
    contact = np.array([False, False, True, True, True])
    known = np.ones(5, dtype=bool)
    meant = intended_waypoints(realised, contact, known)
    np.testing.assert_allclose(meant[:, 0], [0.2, 0.4, 0.6, 0.8, 1.0], atol=1e-9)
    np.testing.assert_allclose(meant[:, 1:], 0.0, atol=1e-9)
    # a turning arc goes on turning at the same rate, in its own body frame
    arc = np.array([[0.2, 0.0, 0.1], [0.4, 0.02, 0.2], [0.4, 0.02, 0.2]])
    turned = intended_waypoints(arc, np.array([False, False, True]), np.ones(3, dtype=bool))
    assert turned[2, 2] == pytest.approx(0.3)
    c, s = math.cos(0.1), math.sin(0.1)
    step = np.array([c * 0.2 + s * 0.02, -s * 0.2 + c * 0.02])  # step 0→1 in the frame of step 0
    np.testing.assert_allclose(turned[2, :2], arc[1, :2] + [math.cos(0.2) * step[0] - math.sin(0.2) * step[1],
                                                           math.sin(0.2) * step[0] + math.cos(0.2) * step[1]], atol=1e-9)
    # a contact at the first step: straight ahead at the realised first step's length
    first = intended_waypoints(np.array([[0.0, 0.15, 0.0], [0.0, 0.3, 0.0]]), np.array([True, True]), np.ones(2, dtype=bool))
    np.testing.assert_allclose(first, [[0.15, 0, 0], [0.3, 0, 0]], atol=1e-9)
    # no known contact, or one past the sequence's known end: unchanged
    np.testing.assert_array_equal(intended_waypoints(realised, np.zeros(5, dtype=bool), known), realised)
    np.testing.assert_array_equal(intended_waypoints(realised, contact, np.zeros(5, dtype=bool)), realised)
