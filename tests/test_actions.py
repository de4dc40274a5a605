import numpy as np
import pytest

from lwmnav.actions import (
    ActionTokenizer,
    CandidateSet,
    future_waypoints,
    increments,
    to_robot_frame,
    to_world_frame,
    wrap_angle,
)
from lwmnav.data.synthetic import smooth_drive


def test_wrap_angle_interval():
    np.testing.assert_allclose(wrap_angle([np.pi, -np.pi, 3 * np.pi, 0.5, -0.5, 2 * np.pi]), [np.pi, np.pi, np.pi, 0.5, -0.5, 0.0], atol=1e-12)
    x = wrap_angle(np.linspace(-20, 20, 1001))
    assert (x > -np.pi).all() and (x <= np.pi).all()


def test_robot_frame_hand_computed():
    # robot at (1, 2) facing +y (yaw π/2): x forward = world +y, y left = world -x
    local = to_robot_frame(np.array([1.0, 2.0]), np.pi / 2, np.array([[1.0, 3.0], [0.0, 2.0], [2.0, 1.0]]), np.array([np.pi / 2, np.pi, 0.0]))
    np.testing.assert_allclose(local, [[1.0, 0.0, 0.0], [0.0, 1.0, np.pi / 2], [-1.0, -1.0, -np.pi / 2]], atol=1e-12)
    # yaw wrap: 3.0 rad → -3.0 rad is a small left turn of 2π - 6 rad, not -6 rad
    np.testing.assert_allclose(to_robot_frame(np.zeros(2), 3.0, np.zeros((1, 2)), np.array([-3.0]))[0, 2], 2 * np.pi - 6.0, atol=1e-12)
    # rotation by 30° then translation
    a = np.deg2rad(30)
    p = np.array([[5.0 + 2 * np.cos(a), -1.0 + 2 * np.sin(a)]])
    np.testing.assert_allclose(to_robot_frame(np.array([5.0, -1.0]), a, p)[0, :2], [2.0, 0.0], atol=1e-12)


def test_world_frame_inverts_robot_frame():
    rng = np.random.default_rng(0)
    xy, yaw = rng.normal(size=(20, 2)) * 5, rng.uniform(-np.pi, np.pi, 20)
    origin, oyaw = np.array([3.0, -4.0]), 2.5
    back = to_world_frame(origin, oyaw, to_robot_frame(origin, oyaw, xy, yaw))
    np.testing.assert_allclose(back[:, :2], xy, atol=1e-9)
    np.testing.assert_allclose(wrap_angle(back[:, 2] - yaw), 0.0, atol=1e-9)


def test_future_waypoints_pad_and_mask():
    pos = np.stack([np.arange(6) * 0.2, np.zeros(6)], axis=1)
    wp, mask = future_waypoints(pos, np.zeros(6), 2, horizon=5)
    np.testing.assert_allclose(wp[:, 0], [0.2, 0.4, 0.6, 0.6, 0.6])
    assert mask.tolist() == [True, True, True, False, False]
    inc = increments(wp)
    np.testing.assert_allclose(inc[:, 0], [0.2, 0.2, 0.2, 0.0, 0.0])


def _drives(n, length, seed, speed_jitter=0.5):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        pos, yaw = smooth_drive(rng, length + 1, speed_jitter=speed_jitter)
        out.append(future_waypoints(pos, yaw, 0, length)[0])
    return np.stack(out)


def test_tokenizer_error_carry_keeps_path_within_the_vocabulary_resolution(tmp_path):
    """Keyframes every 0.2 m (± the overshoot of keyframing, as in the simulator and the paper):
    along 64-step paths the
    decoded path stays within the vocabulary's resolution and does not drift.

    The resolution is its covering radius (the farthest a training increment lies from its
    nearest centre): in one dimension that is half the centre spacing; increments in the
    plane need the 2-D form, which is larger than half the nearest-neighbour spacing.
    """
    train_inc = increments(_drives(200, 63, seed=0, speed_jitter=0.0)).reshape(-1, 2)
    tok = ActionTokenizer.fit(train_inc, seed=0)
    assert tok.vocab_size == 67 and (tok.start, tok.end, tok.pad) == (64, 65, 66)
    covering_radius = np.sqrt(((train_inc[:, None] - tok.centres[None]) ** 2).sum(-1).min(1)).max()
    carry_err, naive_err = [], []
    for path in _drives(20, 64, seed=1, speed_jitter=0.0):
        tokens = tok.encode(path)
        assert tokens[0] == tok.start and tokens[-1] == tok.end and len(tokens) == 66
        decoded = tok.decode(tokens)
        assert decoded.shape == (64, 3)
        carry_err.append(np.linalg.norm(decoded[:, :2] - path[:, :2], axis=1))
        nearest = [int(np.argmin(((tok.centres - d) ** 2).sum(1))) for d in increments(path)]
        naive_err.append(np.linalg.norm(np.cumsum(tok.centres[nearest], axis=0) - path[:, :2], axis=1))
    carry_err, naive_err = np.stack(carry_err), np.stack(naive_err)
    assert carry_err.max() < covering_radius, (carry_err.max(), covering_radius)
    assert naive_err[:, -1].mean() > 2 * carry_err[:, -1].mean()  # without the carry it drifts
    tok.save(tmp_path / "tok.safetensors")
    np.testing.assert_array_equal(ActionTokenizer.load(tmp_path / "tok.safetensors").centres, tok.centres)


def test_tokenizer_decode_rules():
    tok = ActionTokenizer(np.array([[0.2, 0.0], [0.1, 0.1], [0.0, -0.2]]))
    seq = np.array([tok.start, 0, tok.pad, 1, tok.end, 2])
    d = tok.decode(seq)  # stops at [END], skips [START]/[PAD]
    np.testing.assert_allclose(d[:, :2], [[0.2, 0.0], [0.3, 0.1]])
    np.testing.assert_allclose(d[:, 2], [0.0, np.pi / 4])  # yaw = the increment's heading
    # the carry: two 0.15 m steps quantise to 0.2 then 0.1-ish, never two 0.2 m steps
    enc = tok.encode(np.array([[0.15, 0.0], [0.3, 0.0]]), add_special=False)
    assert enc[0] == 0 and enc[1] != 0
    with pytest.raises(ValueError, match="outside the vocabulary"):
        tok.decode(np.array([99]))


def test_candidate_set_fit_save_load(tmp_path):
    train = _drives(150, 63, seed=2)
    cands = CandidateSet.fit(train, k=64, seed=0)
    assert cands.sequences.shape == (64, 63, 3) and cands.horizon == 63
    assert (np.abs(cands.sequences[..., 2]) <= np.pi + 1e-9).all()
    # every training sequence is closer to its nearest centre than to the mean sequence
    d_near = np.min(np.linalg.norm((train[:, None, :, :2] - cands.sequences[None, :, :, :2]), axis=-1).mean(-1), axis=1)
    d_mean = np.linalg.norm(train[..., :2] - train[..., :2].mean(0), axis=-1).mean(-1)
    assert (d_near <= d_mean + 1e-9).mean() > 0.95
    cands.save(tmp_path / "c.safetensors")
    np.testing.assert_array_equal(CandidateSet.load(tmp_path / "c.safetensors").sequences, cands.sequences)
    with pytest.raises(ValueError, match="holds a 'candidate_set', expected a 'action_tokenizer'"):
        ActionTokenizer.load(tmp_path / "c.safetensors")
    with pytest.raises(ValueError, match="needs at least 64 samples"):
        CandidateSet.fit(train[:10])

