"""Topological maps (issue #24, design.md §10): building, routing, localisation, the navigator, the file."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lwmnav.cli import main
from lwmnav.navigate.api import Navigator
from lwmnav.topomap.build import TopoMapConfig, Traversal, build_map, node_indices
from lwmnav.topomap.graph import SEQUENTIAL, SHORTCUT, MapError, TopoMap
from lwmnav.topomap.localise import LocaliseConfig, Localiser
from lwmnav.topomap.navigator import GOAL, TopologicalNavigator, TopoNavConfig
from lwmnav.topomap.scoring import PairScores, short_candidates
from test_wm_cli import TINY  # the tiny world model every command test trains

pytestmark = pytest.mark.usefixtures("one_thread")


# ---------------------------------------------------------------------------------------
# A perfect place scorer: the images carry their pose


def pose_image(pose, size: int = 8) -> np.ndarray:
    """An image whose first two pixels encode (x, y, yaw) in 16 bits each."""
    x, y, yaw = pose
    codes = [round((x + 300) * 100), round((y + 300) * 100), round((math.remainder(yaw, 2 * math.pi) + math.pi) / (2 * math.pi) * 65535)]
    image = np.zeros((size, size, 3), dtype=np.uint8)
    image[0, 0] = [c >> 8 for c in codes]
    image[0, 1] = [c & 255 for c in codes]
    return image


def decode_pose(image: np.ndarray) -> np.ndarray:
    codes = image[0, 0].astype(np.int64) * 256 + image[0, 1].astype(np.int64)
    return np.array([codes[0] / 100 - 300, codes[1] / 100 - 300, codes[2] / 65535 * 2 * math.pi - math.pi])


class TruePoseScorer:
    """Scores by true distance; views facing more than 60° apart never match (they see other things)."""

    def __init__(self):
        self.pairs_scored = 0

    def prepare(self, images):
        images = np.asarray(images)
        return np.stack([decode_pose(im) for im in (images if images.ndim == 4 else images[None])])

    def compare(self, obs, goals) -> PairScores:
        self.pairs_scored += len(obs)
        d = np.linalg.norm(obs[:, :2] - goals[:, :2], axis=1)
        facing = np.abs(np.remainder(obs[:, 2] - goals[:, 2] + np.pi, 2 * np.pi) - np.pi) < math.radians(60)
        residual = np.where(facing, d, 99.0)
        return PairScores(-np.log(residual + 0.01), residual, d)


def walk(points, spacing: float = 0.2) -> np.ndarray:
    """Poses every ``spacing`` m along a polyline, each facing along its segment."""
    points = np.asarray(points, dtype=np.float64)
    seg = np.diff(points, axis=0)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(seg, axis=1))])
    s = np.arange(0, cum[-1] + 1e-9, spacing)
    idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    xy = points[idx] + seg[idx] * ((s - cum[idx]) / np.linalg.norm(seg[idx], axis=1))[:, None]
    yaw = np.arctan2(seg[idx, 1], seg[idx, 0])
    return np.concatenate([xy, yaw[:, None]], axis=1)


def traversal(name, points) -> Traversal:
    poses = walk(points)
    return Traversal(name, np.stack([pose_image(p) for p in poses]), np.arange(len(poses)), poses)


def two_corridors() -> list[Traversal]:
    """A drives east along y = 0 for 10 m. B drives south along x = 2 for 5 m, then east along
    y = 0.05, over A's x = 2…8: only that stretch shows the same places facing the same way."""
    return [traversal("A", [(0, 0), (10, 0)]), traversal("B", [(2, 5.05), (2, 0.05), (8, 0.05)])]


def test_a_map_of_two_corridors_has_its_nodes_edges_and_only_the_shortcuts_its_images_allow():
    cfg = TopoMapConfig(node_spacing_m=1.0, retrieve=40, min_gap_nodes=2)
    topomap = build_map(two_corridors(), TruePoseScorer(), cfg)
    a, b = topomap.traversal == 0, topomap.traversal == 1
    assert a.sum() == 11 and b.sum() == 12  # a node per metre: 0…10 m of A, 0…11 m of B
    np.testing.assert_allclose(topomap.poses[a, 0], np.arange(11), atol=1e-6)
    seq = topomap.edges[topomap.kinds == SEQUENTIAL]
    assert len(seq) == 21 and all(v == u + 1 and topomap.traversal[u] == topomap.traversal[v] for u, v in seq)
    np.testing.assert_allclose(topomap.lengths[topomap.kinds == SEQUENTIAL], 1.0, atol=1e-6)  # odometry
    cuts = topomap.edges[topomap.kinds == SHORTCUT]
    pairs = {tuple(sorted(p)) for p in cuts.tolist()}
    assert len(cuts) == 2 * len(pairs)  # both directions of every pair
    # Exactly B's east-bound nodes (x = 2 … 8, 5 cm aside) join A's node at the same x.
    assert len(pairs) == 7
    for u, v in pairs:
        assert {topomap.traversal[u], topomap.traversal[v]} == {0, 1}
        assert np.linalg.norm(topomap.poses[u, :2] - topomap.poses[v, :2]) < 0.06
        assert abs(topomap.poses[u, 2] - topomap.poses[v, 2]) < 1e-6
    assert topomap.meta["shortcuts"] == 7 and topomap.meta["nodes"] == 23


def test_retrieval_bounds_the_pairs_the_world_model_scores():
    scorer = TruePoseScorer()
    topomap = build_map(two_corridors(), scorer, TopoMapConfig(retrieve=2, min_gap_nodes=2))
    n = len(topomap)
    proposals = topomap.meta["shortcut_proposals"]
    assert proposals <= 2 * n
    # Both directions of every proposal, and of at most two neighbour pairs of each: linear in n.
    assert 2 * proposals <= scorer.pairs_scored <= 6 * proposals


def test_a_lone_matching_view_makes_no_shortcut_without_sequence_support():
    """C glances along A's heading at one node only (x = 4.8), then turns north, away from A."""
    trs = [traversal("A", [(0, 0), (10, 0)]), traversal("C", [(4.8, 0.0), (5.0, 0.0), (5.0, 3.0)])]
    alone = build_map(trs, TruePoseScorer(), TopoMapConfig(retrieve=40, max_residual_m=0.25, support_residual_m=0.0))
    pairs = {tuple(sorted(p)) for p in alone.edges[alone.kinds == SHORTCUT].tolist()}
    assert len(pairs) == 1 and np.allclose(sorted(alone.poses[list(pairs.pop()), 0]), [4.8, 5.0])
    supported = build_map(trs, TruePoseScorer(), TopoMapConfig(retrieve=40, max_residual_m=0.25, support_residual_m=0.3))
    assert supported.shortcut_count == 0


def test_without_odometry_nodes_are_every_nth_keyframe_and_lengths_are_estimated():
    trs = [Traversal(t.name, t.images, t.keyframes, None) for t in two_corridors()]
    topomap = build_map(trs, TruePoseScorer(), TopoMapConfig(node_every=5, retrieve=40))
    assert (topomap.traversal == 0).sum() == len(node_indices(None, len(trs[0].images), 1.0, 5)) == 11
    assert np.isnan(topomap.poses).all()
    np.testing.assert_allclose(topomap.lengths[topomap.kinds == SEQUENTIAL][:10], 1.0, atol=0.01)


# ---------------------------------------------------------------------------------------
# Routes


def fixture_graph() -> TopoMap:
    """0 → 1 → 2 → 3 (1 m each), a long 0 → 3 (5 m), a short detour 1 → 4 → 3 (0.5 m each), 5 isolated."""
    edges = [(0, 1), (1, 2), (2, 3), (0, 3), (1, 4), (4, 3)]
    lengths = [1, 1, 1, 5, 0.5, 0.5]
    n = 6
    return TopoMap(np.zeros((n, 4, 4, 3), np.uint8), np.zeros(n), np.arange(n), np.full((n, 3), np.nan), edges, lengths,
                   [SEQUENTIAL] * 4 + [SHORTCUT] * 2)


def test_dijkstra_routes_on_a_fixture_graph():
    g = fixture_graph()
    assert g.route(0, 3) == [0, 1, 4, 3]
    assert g.route(2, 3) == [2, 3]
    assert g.route(3, 0) is None  # edges are directed
    assert g.route(5, 3) is None
    tree = g.routes_to(3)
    np.testing.assert_allclose(tree.distance[[0, 1, 2, 3, 4]], [2.0, 1.0, 1.0, 0.0, 0.5])
    assert not tree.reachable(5)
    assert g.without_shortcuts().route(0, 3) == [0, 1, 2, 3]
    with pytest.raises(IndexError):
        g.routes_to(6)


def test_parallel_edges_keep_the_shortest():
    g = TopoMap(np.zeros((2, 4, 4, 3), np.uint8), [0, 0], [0, 1], np.full((2, 3), np.nan), [(0, 1), (0, 1)], [3.0, 1.0],
                [SEQUENTIAL, SHORTCUT])
    assert g.routes_to(1).distance[0] == pytest.approx(1.0)


# ---------------------------------------------------------------------------------------
# Localisation


def corridor_map() -> TopoMap:
    return build_map([traversal("A", [(0, 0), (10, 0)])], TruePoseScorer(), TopoMapConfig(retrieve=1))


def test_localisation_with_a_perfect_scorer_returns_the_true_node_and_searches_a_window():
    topomap = corridor_map()
    loc = Localiser(topomap, TruePoseScorer(), LocaliseConfig(window_hops=2, lost_residual_m=0.8, lost_steps=2, found_residual_m=0.4))
    first = loc.step(pose_image((5.05, 0.0, 0.0)))
    assert first.node == 5 and first.global_search and first.searched == 11 and not first.lost
    second = loc.step(pose_image((6.1, 0.0, 0.0)))
    assert second.node == 6 and not second.global_search and second.searched == 5  # nodes 3…7
    # Carried to x = 1 (outside the window): the window's best is 2 m off, twice, then lost.
    far = [loc.step(pose_image((1.0, 0.0, 0.0))) for _ in range(3)]
    assert [e.lost for e in far[:2]] == [False, True] and not far[0].global_search
    assert far[2].global_search and far[2].node == 1 and not far[2].lost
    # The goal's node: the one from which the goal view is nearest.
    assert loc.locate_goal(pose_image((8.9, 0.02, 0.0)))[0] == 9


def test_localisation_config_needs_hysteresis():
    with pytest.raises(ValueError, match="hysteresis"):
        LocaliseConfig(lost_residual_m=0.3, found_residual_m=0.5)


# ---------------------------------------------------------------------------------------
# The navigator


class RecordingNavigator(Navigator):
    def __init__(self):
        self.goals = []

    def reset(self, goal_image):
        self.goals.append(decode_pose(goal_image))

    def act(self, image):
        return np.array([[0.2, 0.0, 0.0]])


def test_the_navigator_follows_the_route_replans_off_it_and_hands_over_the_goal():
    topomap = build_map(two_corridors(), TruePoseScorer(), TopoMapConfig(retrieve=40, min_gap_nodes=2))
    local = RecordingNavigator()
    nav = TopologicalNavigator(local, TruePoseScorer(), TopoNavConfig(lookahead=2, final_m=1.5, release_m=3.0), topomap)
    nav.reset(pose_image((9.4, 0.0, 0.0)))
    assert topomap.poses[nav.goal_node, 0] == pytest.approx(9.0)
    # At B's start (heading south): the route runs down B and east, two nodes ahead is y = 3.05.
    nav.act(pose_image((2.0, 5.05, -math.pi / 2)))
    np.testing.assert_allclose(local.goals[-1][:2], [2.0, 3.05], atol=1e-6)
    assert not nav.history[-1].replanned
    # Carried onto A at x = 0, off the route and out of the window: lost after three poor
    # windowed scores, then found by the global search, and the route re-planned from there.
    for _ in range(4):
        nav.act(pose_image((0.0, 0.0, 0.0)))
    assert [h.lost for h in nav.history[1:4]] == [False, False, True]
    last = nav.history[-1]
    assert last.global_search and last.replanned and topomap.traversal[last.node] == 0 and topomap.poses[last.node, 0] == 0
    np.testing.assert_allclose(local.goals[-1][:2], [2.0, 0.0], atol=1e-6)
    # Driving on along A, near the goal's node the goal image itself is the subgoal.
    for x in (2.0, 4.0, 6.0, 8.0):
        nav.act(pose_image((x, 0.0, 0.0)))
    assert [h.subgoal == GOAL for h in nav.history[-4:]] == [False, False, False, True]
    assert nav.history[-1].subgoal == GOAL
    np.testing.assert_allclose(local.goals[-1][:2], [9.4, 0.0], atol=1e-6)
    # Without shortcuts the same start still has a route (B's chain never joins A's: none).
    single = TopologicalNavigator(RecordingNavigator(), TruePoseScorer(), TopoNavConfig(shortcuts=False), topomap)
    single.reset(pose_image((9.4, 0.0, 0.0)))
    single.act(pose_image((2.0, 5.05, -math.pi / 2)))
    assert single.history[-1].subgoal == GOAL and math.isinf(single.history[-1].route_m)


def test_the_local_navigator_hears_the_bumper_through_the_map():
    from lwmnav.navigate.reflex import BumperReflex

    topomap = build_map(two_corridors(), TruePoseScorer(), TopoMapConfig(retrieve=40, min_gap_nodes=2))
    nav = TopologicalNavigator(BumperReflex(RecordingNavigator()), TruePoseScorer(), topomap=topomap)
    nav.reset(pose_image((9.4, 0.0, 0.0)))
    view = pose_image((2.0, 0.0, 0.0))
    np.testing.assert_allclose(nav.act(view).waypoints, [[0.2, 0.0, 0.0]])
    nav.sense_contact(0.0)
    escape = nav.act(view).waypoints  # the reflex's one answer: 0.4 m, 110° off the wall ahead
    assert escape.shape == (1, 3) and abs(escape[0, 2]) == pytest.approx(math.radians(110))
    np.testing.assert_allclose(nav.act(view).waypoints, [[0.2, 0.0, 0.0]])


def test_the_navigator_needs_a_map_and_a_goal():
    nav = TopologicalNavigator(RecordingNavigator(), TruePoseScorer())
    with pytest.raises(RuntimeError, match="map"):
        nav.reset(pose_image((0, 0, 0)))
    nav.set_map(corridor_map())
    with pytest.raises(RuntimeError, match="reset"):
        nav.act(pose_image((0, 0, 0)))


# ---------------------------------------------------------------------------------------
# The graph file


def test_a_graph_file_round_trips(tmp_path):
    topomap = build_map(two_corridors(), TruePoseScorer(), TopoMapConfig(retrieve=40, min_gap_nodes=2), meta={"model_run": "runs/x"})
    path = topomap.save(tmp_path / "map.npz")
    back = TopoMap.load(path)
    for name in ("images", "traversal", "keyframe", "edges", "lengths", "kinds"):
        np.testing.assert_array_equal(getattr(back, name), getattr(topomap, name))
    np.testing.assert_array_equal(back.poses, topomap.poses)
    assert back.meta["model_run"] == "runs/x" and back.meta["shortcuts"] == 7
    assert back.route(0, 10) == topomap.route(0, 10)


def test_corrupt_or_foreign_graph_files_give_clear_errors(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip at all")
    with pytest.raises(MapError, match="bad.npz: not a readable graph file"):
        TopoMap.load(bad)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, weights=np.zeros(3))
    with pytest.raises(MapError, match="no header"):
        TopoMap.load(foreign)
    other = tmp_path / "other.npz"
    np.savez(other, header=np.frombuffer(json.dumps({"format": "something-else"}).encode(), np.uint8))
    with pytest.raises(MapError, match="expected 'lwmnav-topomap'"):
        TopoMap.load(other)
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, header=np.array([{"format": "lwmnav-topomap"}], dtype=object))
    with pytest.raises(MapError, match="pickled.npz"):
        TopoMap.load(pickled)  # object arrays need pickle: refused, never run
    good = corridor_map()
    broken = tmp_path / "broken.npz"
    good.save(broken)
    with np.load(broken) as data:
        arrays = dict(data)
    arrays["edges"] = np.array([[0, 99]])
    arrays["lengths"], arrays["kinds"] = np.array([1.0]), np.array([0])
    np.savez(broken, **arrays)
    with pytest.raises(MapError, match="broken.npz: topological map: an edge names node 99"):
        TopoMap.load(broken)
    with pytest.raises(MapError, match="no such graph file"):
        TopoMap.load(tmp_path / "missing.npz")


def test_short_candidates_are_spread_and_cut():
    rng = np.random.default_rng(0)
    seqs = np.cumsum(rng.normal(0.1, 0.05, (64, 16, 3)), axis=1)
    short = short_candidates(seqs, count=8, steps=4)
    assert short.shape == (8, 4, 3)
    ends = short[:, -1, :2]
    first = np.argmin(np.linalg.norm(seqs[:, 3, :2], axis=1))
    np.testing.assert_array_equal(short[0], seqs[first, :4])
    assert len({tuple(e) for e in ends.round(6)}) == 8


# ---------------------------------------------------------------------------------------
# The commands, with a tiny trained world model




@pytest.fixture(scope="module")
def wm_run(tmp_path_factory):
    from lwmnav.data.synthetic import write_synthetic_dataset

    root = tmp_path_factory.mktemp("topomap")
    data = write_synthetic_dataset(root / "ds", num_trajectories=8, length=30, image_size=(32, 32))
    assert main(["data", "split", "--dataset", str(data)]) == 0
    wm = root / "wm"
    assert main(["train", "wm", "--config", "configs/wm/tiny-p.yaml", "--data.dataset", str(data), "--train.out", str(wm),
                 "--train.max-steps", "2", *TINY]) == 0
    return data, wm


def test_map_build_and_show_commands(wm_run, tmp_path, capsys):
    data, wm = wm_run
    out = tmp_path / "map.npz"
    assert main(["map", "build", "--run", str(wm), "--data", str(data), "--trajectories", "traj_000,traj_001",
                 "--node-spacing-m", "0.5", "--out", str(out)]) == 0
    topomap = TopoMap.load(out)
    assert topomap.meta["traversals"] == ["traj_000", "traj_001"] and topomap.meta["model_run"].endswith("wm")
    assert topomap.images.shape[1:] == (32, 32, 3) and len(topomap) == topomap.meta["nodes"]
    assert (topomap.kinds == SEQUENTIAL).sum() == len(topomap) - 2
    assert "nodes from 2 traversal(s)" in capsys.readouterr().out
    png = tmp_path / "map.png"
    assert main(["map", "show", "--map", str(out), "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert main(["map", "show", "--map", str(out), "--out", str(png), "--layout", "graph"]) == 0
    assert main(["map", "build", "--run", str(wm), "--data", str(data), "--trajectories", "nope", "--out", str(out)]) == 2
    assert "no trajectory folder named ['nope']" in capsys.readouterr().err


def test_eval_nav_topomap_mode_runs_every_kind_of_navigator(wm_run, tmp_path):
    _, wm = wm_run
    out = tmp_path / "nav"
    assert main(["eval", "nav", "--mode", "topomap", "--episodes", "2", "--worlds", "1", "--min-m", "6", "--max-m", "12",
                 "--max-steps", "4", "--image-size", "32", "--world.min-rooms", "3", "--world.max-rooms", "4",
                 "--topomap.traversals", "1", "--topomap.traversal-m", "20", "--progress", "false", "--maps", "1",
                 "--navigators", f"topo=topomap:{wm},single=topomap:{wm}:shortcuts=false,planner:{wm},route=route:planner:{wm}",
                 "--out", str(out)]) == 0
    result = json.loads((out / "nav.json").read_text())
    assert result["navigators"] == ["topo", "single", f"planner:{wm.name}", "route"]
    topo = result["topomap"]["topo"]
    assert topo["localisation_error_m_median"] is not None and 0 <= topo["lost_step_fraction"] <= 1
    assert set(result["topomap"]) == {"topo", "single"}
    assert len(result["topomap_steps"]["topo"]) == 2 and all(len(h) >= 1 for h in result["topomap_steps"]["topo"])
    route_records = [r for r in result["records"] if r["navigator"] == "route"]
    assert all(r["subgoals"] >= 2 for r in route_records)  # 6–12 m at one subgoal every 2 m
    assert all(r["subgoals"] == 0 for r in result["records"] if r["navigator"] != "route")
    assert result["maps"][0]["nodes"] >= 10 and "geodesic_progress" in result["metrics"]["topo"]
    assert "Long-range navigation" in (out / "nav.md").read_text()
    assert (out / result["episode_maps"][0]).read_bytes()[:4] == b"\x89PNG"
    graph = TopoMap.load(next((out / "graphs").glob("wm_world*.npz")))
    assert len(graph) == result["maps"][0]["nodes"] and graph.meta["world_seed"] == result["episodes"][0]["world_seed"]
    # `report nav` rescores a topomap-mode nav.json as well, to the same numbers and tables
    table = (out / "nav.md").read_text()
    assert main(["report", "nav", str(out / "nav.json")]) == 0
    rescored = json.loads((out / "nav.json").read_text())
    assert rescored["metrics"] == result["metrics"] and rescored["topomap"] == result["topomap"]
    assert (out / "nav.md").read_text() == table


def test_a_lost_robot_searches_the_whole_map_every_few_steps_only():
    topomap = corridor_map()
    loc = Localiser(topomap, TruePoseScorer(), LocaliseConfig(window_hops=1, lost_steps=1, lost_residual_m=0.8,
                                                                found_residual_m=0.4, global_every=3))
    loc.step(pose_image((5.0, 0.0, 0.0)))
    nowhere = pose_image((5.0, 0.0, math.pi))  # facing the other way: no node matches
    searches = [loc.step(nowhere).global_search for _ in range(7)]
    assert searches == [False, True, False, False, True, False, False]
