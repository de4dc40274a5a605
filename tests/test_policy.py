"""The LWM token policy, pseudo-labels and policy metrics."""

import json

import numpy as np
import pytest
import torch

import lwmnav.train.policy as policy_mod
from lwmnav.actions import ActionTokenizer
from lwmnav.cli import main
from lwmnav.data.dataset import NavDataset, PoseAccessError
from lwmnav.data.synthetic import write_synthetic_dataset
from lwmnav.data.labels import read_labels
from lwmnav.label import LabelConfig, label_video
from lwmnav.models.encoders import EncoderConfig
from lwmnav.models.policy import LWMPolicy, PolicyConfig
from lwmnav.models.policy_api import PolicyOutput
from tiny import WM_FLAGS

WM_TINY = WM_FLAGS
POLICY_TINY = [
    "--model.encoder.image-size", "32", "--model.encoder.width", "32", "--model.encoder.depth", "1", "--model.encoder.heads", "2",
    "--model.width", "32", "--model.heads", "2", "--model.ffn", "64", "--model.layers", "1",
    "--train.batch-size", "8", "--train.workers", "0",
]


def tiny_policy(horizon=6, centres=None, goal_input="early_fusion", context_frames=0):
    torch.manual_seed(0)
    enc = EncoderConfig(kind="conv", image_size=32, patch_size=8, width=32, depth=1, heads=2, in_chans=6 if goal_input == "early_fusion" else 3)
    cfg = PolicyConfig(encoder=enc, goal_input=goal_input, num_actions=8, horizon=horizon, width=32, layers=2, heads=2, ffn=64,
                       context_frames=context_frames)
    if centres is None:
        angles = np.linspace(-0.6, 0.6, 8)
        centres = torch.tensor(np.stack([0.2 * np.cos(angles), 0.2 * np.sin(angles)], axis=1)).float()
    return LWMPolicy(cfg, centres)


def test_policy_output_final_and_at_step():
    wp = torch.arange(2 * 4 * 3, dtype=torch.float32).view(2, 4, 3)
    out = PolicyOutput(wp, torch.tensor([2, 4]))
    torch.testing.assert_close(out.final(), torch.stack([wp[0, 1], wp[1, 3]]))
    torch.testing.assert_close(out.at_step(torch.tensor([5, 1])), torch.stack([wp[0, 1], wp[1, 0]]))


@pytest.mark.parametrize("goal_input", ["early_fusion", "separate"])
def test_generation_rules_and_decoding(goal_input):
    policy = tiny_policy(goal_input=goal_input).eval()
    obs, goal = torch.randn(3, 3, 32, 32), torch.randn(3, 3, 32, 32)
    gen = policy.generate(obs, goal, temperature=1.5, generator=torch.Generator().manual_seed(0))
    assert gen.tokens.shape == (3, 7) and gen.log_probs.shape == (3, 7)
    for b in range(3):
        row = gen.tokens[b].tolist()
        n = int(gen.lengths[b])
        assert 1 <= n <= 6
        assert all(t < 8 for t in row[:n])  # actions first
        if n < 6 or len(row) > n:
            assert row[n] == policy.end  # then [END] (forced after H actions)
        assert all(t == policy.pad for t in row[n + 1 :])
        assert (gen.log_probs[b, n + 1 :] == 0).all() and (gen.log_probs[b, :n] < 0).all()
        assert gen.log_probs[b, n] <= 0  # [END]: certain (0) when forced after H actions
    out = policy.decode(gen.tokens)
    tok = ActionTokenizer(policy.centres.double().numpy())
    for b in range(3):
        ref = tok.decode(np.concatenate([[policy.start], gen.tokens[b].numpy()]))
        np.testing.assert_allclose(out.waypoints[b, : out.lengths[b]].numpy(), ref, atol=1e-5)
        np.testing.assert_allclose(out.final()[b].numpy(), ref[-1], atol=1e-5)


def test_sampled_log_probs_match_recomputation():
    policy = tiny_policy().eval()
    obs, goal = torch.randn(4, 3, 32, 32), torch.randn(4, 3, 32, 32)
    for temperature in (1.0, 0.7):
        gen = policy.generate(obs, goal, temperature=temperature, generator=torch.Generator().manual_seed(1))
        again = policy.sequence_log_probs(obs, goal, gen.tokens, temperature=temperature)
        torch.testing.assert_close(again, gen.log_probs, atol=1e-5, rtol=1e-5)
    # the same generator seed samples the same sequences
    a = policy.generate(obs, goal, temperature=1.0, generator=torch.Generator().manual_seed(3))
    b = policy.generate(obs, goal, temperature=1.0, generator=torch.Generator().manual_seed(3))
    assert torch.equal(a.tokens, b.tokens)


def test_top_k_restricts_sampling():
    policy = tiny_policy().eval()
    obs, goal = torch.randn(1, 3, 32, 32), torch.randn(1, 3, 32, 32)
    first_logits = policy._allowed(policy.logits(policy.encode(obs, goal), torch.full((1, 1), policy.start))[:, -1], 0)
    top2 = set(torch.topk(first_logits, 2).indices[0].tolist())
    for s in range(20):
        gen = policy.generate(obs, goal, temperature=5.0, top_k=2, generator=torch.Generator().manual_seed(s))
        assert int(gen.tokens[0, 0]) in top2


def test_policy_overfits_label_sequences():
    """Greedy decoding reproduces a handful of training sequences exactly."""
    policy = tiny_policy(horizon=6)
    torch.manual_seed(1)
    obs, goal = torch.randn(4, 3, 32, 32), torch.randn(4, 3, 32, 32)
    seqs = [[1, 2, 3], [5, 5, 5, 5, 5], [0], [7, 6, 5, 4, 3, 2]]
    tokens = torch.full((4, 8), policy.pad)
    for b, s in enumerate(seqs):
        row = [policy.start, *s, policy.end]
        tokens[b, : len(row)] = torch.tensor(row)
    opt = torch.optim.Adam(policy.parameters(), lr=3e-3)
    batch = {"obs": obs, "goal": goal, "tokens": tokens}
    for _ in range(150):
        loss, metrics = policy.loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.05 and metrics["token_accuracy"] == 1.0
    policy.eval()
    gen = policy.generate(obs, goal)
    for b, s in enumerate(seqs):
        assert gen.tokens[b, : len(s) + 1].tolist() == [*s, policy.end]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("pol")
    data = write_synthetic_dataset(root / "ds", num_trajectories=24, length=40, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(data)]) == 0
    wm = root / "wm"
    assert main(["train", "wm", "--config", "configs/wm/tiny-p.yaml", "--data.dataset", str(data), "--train.out", str(wm),
                 "--train.max-steps", "4", *WM_TINY]) == 0
    return data, wm


def test_label_is_reproducible_and_reads_no_poses(trained, tmp_path, monkeypatch, capsys):
    data, wm = trained

    def forbidden(self, split):
        raise AssertionError("world-model labelling read poses")

    monkeypatch.setattr(NavDataset, "poses_for_evaluation", forbidden)
    cfg = dict(world_model=str(wm), dataset=str(data), gap_min=2, stride=3, batch_size=5, chunk=7)
    a = label_video(LabelConfig(**cfg, out=str(tmp_path / "a.safetensors")), progress=False)
    b = label_video(LabelConfig(**cfg, out=str(tmp_path / "b.safetensors")), progress=False)
    la, lb = read_labels(a["labels"]), read_labels(b["labels"])
    assert len(la) > 10 and np.array_equal(la.tokens, lb.tokens) and np.array_equal(la.pairs, lb.pairs)
    assert la.meta["world_model"]["id"] and la.meta["split"] == "train_b"
    names_b = set(NavDataset(data).splits.train_b)
    assert set(la.names) == names_b
    # labels are the chosen candidate truncated at j*, tokenised
    from lwmnav.actions import CandidateSet

    cand = CandidateSet.load(wm / "candidates.safetensors").sequences
    tok = ActionTokenizer(la.centres)
    for n in range(len(la)):
        i, j = la.choices[n]
        np.testing.assert_allclose(tok.decode(la.tokens[n])[-1, :2], cand[i, j, :2], atol=0.06)
        assert la.pairs[n, 2] - la.pairs[n, 1] >= 2
    with pytest.raises(PoseAccessError):
        NavDataset(data).labeled("train_b")
    # another seed draws other goal gaps
    c = label_video(LabelConfig(**{**cfg, "seed": 1}, out=str(tmp_path / "c.safetensors")), progress=False)
    assert not np.array_equal(read_labels(c["labels"]).pairs, la.pairs)


def test_label_with_a_baseline_world_model(trained, tmp_path):
    """DINO-WM (any scorer) labels half B like the LWM: its best (i*, j*) per pair."""
    import shutil

    from lwmnav.data.loader import ImageConfig
    from lwmnav.data.samples import UnlabeledPairs
    from lwmnav.models.baselines.dino_wm import DinoWM, DinoWMConfig
    from lwmnav.models.encoders import EncoderConfig
    from lwmnav.train.trainer import MODEL_FILE, save_weights
    from lwmnav.train.wm_baselines import save_model_config

    data, wm = trained
    torch.manual_seed(3)
    model = DinoWM(DinoWMConfig(encoder=EncoderConfig(image_size=32, width=32, depth=1, heads=2, frozen=True),
                                width=32, depth=1, heads=2, ffn=64, horizon=8, action_dim=4)).eval()
    run = tmp_path / "dino"
    run.mkdir()
    save_model_config("dino_wm", model, run)
    save_weights(model, run / MODEL_FILE)
    for name in ("candidates.safetensors", "tokenizer.safetensors"):
        shutil.copyfile(wm / name, run / name)
    out = label_video(LabelConfig(world_model=str(run), dataset=str(data), gap_min=2, stride=9, out=str(tmp_path / "d.safetensors")),
                      progress=False)
    labels = read_labels(out["labels"])
    assert len(labels) > 3 and "dino_wm" in labels.meta["world_model"]["config"]
    from lwmnav.actions import CandidateSet

    cand = torch.from_numpy(CandidateSet.load(run / "candidates.safetensors").sequences).float()
    pairs = UnlabeledPairs(NavDataset(data).unlabeled("train_b"), ImageConfig(size=(32, 32)), 2, 8, stride=9)
    for n in range(0, len(labels), max(1, len(labels) // 3)):
        k, t, g = labels.pairs[n]
        item = next(pairs[i] for i in range(len(pairs)) if pairs.pair(i) == (k, t, g))
        scores = model.score(item["obs"], item["goal"], cand)
        assert tuple(labels.choices[n]) == tuple(int(v) for v in divmod(int(torch.argmax(scores)), scores.shape[1]))


def test_label_resumes_from_partial(trained, tmp_path, monkeypatch):
    import lwmnav.label as label_mod

    data, wm = trained
    cfg = LabelConfig(world_model=str(wm), dataset=str(data), gap_min=2, stride=3, batch_size=4, chunk=8, out=str(tmp_path / "l.safetensors"))
    full = read_labels(label_video(cfg, progress=False)["labels"])
    (tmp_path / "l.safetensors").unlink()
    real_save, calls = label_mod.save_labels, []

    def crash_after_first_partial(path, labels):
        real_save(path, labels)
        calls.append(len(labels))
        raise KeyboardInterrupt

    monkeypatch.setattr(label_mod, "save_labels", crash_after_first_partial)
    with pytest.raises(KeyboardInterrupt):
        label_video(cfg, progress=False)
    assert calls == [8] and (tmp_path / "l.safetensors.partial").is_file()
    monkeypatch.setattr(label_mod, "save_labels", real_save)
    resumed = read_labels(label_video(cfg, progress=False)["labels"])
    assert np.array_equal(resumed.tokens, full.tokens) and not (tmp_path / "l.safetensors.partial").exists()


def test_label_train_eval_policy_cli(trained, tmp_path, capsys, monkeypatch):
    data, wm = trained
    labels = tmp_path / "labels.safetensors"
    assert main(["label", "--world-model", str(wm), "--dataset", str(data), "--gap-min", "2", "--stride", "3", "--out", str(labels)]) == 0
    out = capsys.readouterr().out
    assert "label quality" in out
    quality = json.loads(labels.with_suffix(".json").read_text())["quality"]
    # the quality is the mean distance of each label's last waypoint to the true goal pose, recomputed here from the poses
    written = read_labels(labels)
    video = NavDataset(data).poses_for_evaluation(written.meta.get("split", "train_b"))
    errors = []
    for n in range(len(written)):
        ti, t, g = (int(v) for v in written.pairs[n])
        traj = video.by_name(written.names[ti])
        dx, dy = traj.position[g] - traj.position[t]
        c, s_ = np.cos(traj.yaw[t]), np.sin(traj.yaw[t])
        errors.append(np.hypot(written.decoded(n)[-1][0] - (c * dx + s_ * dy), written.decoded(n)[-1][1] - (-s_ * dx + c * dy)))
    assert quality["pairs"] == len(written) > 10 and quality["pe"] == pytest.approx(float(np.mean(errors)), rel=1e-6)
    truth = tmp_path / "truth.safetensors"
    assert main(["label", "--world-model", str(wm), "--dataset", str(data), "--source", "true_poses", "--gap-min", "2", "--stride", "3",
                 "--out", str(truth)]) == 0
    truth_quality = json.loads(truth.with_suffix(".json").read_text())["quality"]
    assert truth_quality["pe"] < 0.1 < quality["pe"]  # true-pose labels are exact up to tokenisation; a 5-step model's are not
    run = tmp_path / "policy"
    trained_models = []
    real_train = policy_mod.train

    def keep_model(cfg, model, *args, **kwargs):
        trained_models.append(model)
        return real_train(cfg, model, *args, **kwargs)

    monkeypatch.setattr(policy_mod, "train", keep_model)
    assert main(["train", "policy", "--config", "configs/policy/lwm-tiny.yaml", "--data.labels", str(truth), "--data.dataset", str(data),
                 "--train.out", str(run), "--train.max-steps", "5", *POLICY_TINY]) == 0
    assert (run / "model.safetensors").is_file() and (run / "policy.yaml").is_file()
    assert main(["eval", "policy", "--checkpoint", str(run), "--dataset", str(data), "--horizon", "8", "--gap-min", "2", "--stride", "4"]) == 0
    result = json.loads((run / "eval_policy.json").read_text())
    m = result["metrics"]
    assert m["samples"] > 0 and m["pe"] > 0 and 1 <= m["steps"] <= 8
    assert "PE at goal step" in (run / "eval_policy.md").read_text()
    # save -> load gives the predictions of the model that was trained and saved
    from lwmnav.train.policy import load_policy_run

    loaded, trained_model = load_policy_run(run), trained_models[0].eval()
    obs, goal = torch.randn(2, 3, 32, 32), torch.randn(2, 3, 32, 32)
    torch.testing.assert_close(loaded.predict(obs, goal).waypoints, trained_model.predict(obs, goal).waypoints, rtol=0, atol=0)
    assert not torch.equal(loaded.predict(obs, goal).waypoints, tiny_policy().predict(obs, goal).waypoints)


def test_mirrored_label_samples(trained, tmp_path):
    from lwmnav.data.loader import ImageConfig
    from lwmnav.data.samples import LabelSamples

    data, wm = trained
    out = label_video(LabelConfig(world_model=str(wm), dataset=str(data), gap_min=2, stride=3, source="true_poses",
                                  out=str(tmp_path / "t.safetensors")), progress=False)
    labels = read_labels(out["labels"])
    plain = LabelSamples(labels, NavDataset(data), ImageConfig(size=(32, 32)))
    always = LabelSamples(labels, NavDataset(data), ImageConfig(size=(32, 32)), mirror=1.0)
    tok = ActionTokenizer(labels.centres)
    for n in range(0, len(labels), 5):
        a, b = plain[n], always[n]
        torch.testing.assert_close(b["obs"], a["obs"].flip(-1))
        torch.testing.assert_close(b["goal"], a["goal"].flip(-1))
        assert b["tokens"].shape == a["tokens"].shape and int(b["tokens"][0]) == tok.start
        pa, pb = tok.decode(a["tokens"].numpy()), tok.decode(b["tokens"].numpy())
        # the mirrored label ends where the mirrored path ends, within the vocabulary's resolution
        np.testing.assert_allclose(pb[-1, :2], pa[-1, :2] * np.array([1.0, -1.0]), atol=0.08)
    with pytest.raises(ValueError, match="probability"):
        LabelSamples(labels, NavDataset(data), ImageConfig(size=(32, 32)), mirror=2.0)
