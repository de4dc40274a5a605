"""Fault injection on the data side (issue #22 items 1, 6, 8–13, 18; issue #21's collision flag).

Every test builds a tiny dataset or file of its own, breaks it the way a user's data can be
broken, and asserts what the user is told and that nothing unsafe or wrong happened.
"""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest

from lwmnav.cli import main
from lwmnav.data.trajectory import DataError, check_dataset, read_trajectory, write_trajectory


def frames(n, size=(16, 12), seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, size=(size[1], size[0], 3), dtype=np.uint8) for _ in range(n)]


def straight(n, spacing=0.2):
    position = np.stack([spacing * np.arange(n), np.zeros(n)], axis=1)
    return position, np.zeros(n)


# ---------------------------------------------------------------------------------------
# Item 1: a crafted traj_data.pkl must not run code


class Payload:
    """Unpickling this calls os.system, which creates the marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def write_malicious(traj_dir, marker):
    position, yaw = straight(3)
    write_trajectory(traj_dir, frames(3), position, yaw)
    with open(traj_dir / "traj_data.pkl", "wb") as fh:
        pickle.dump({"position": position, "yaw": yaw, "note": Payload(marker)}, fh)


def test_malicious_pickle_is_refused_and_its_payload_does_not_run(tmp_path, capsys):
    marker = tmp_path / "pwned"
    write_malicious(tmp_path / "ds" / "t0", marker)
    position, yaw = straight(4)
    write_trajectory(tmp_path / "ds" / "t1", frames(4), position, yaw)
    with pytest.raises(DataError, match=r"t0/traj_data\.pkl: refused to unpickle the global `(posix|os|nt)\.system`"):
        read_trajectory(tmp_path / "ds" / "t0")
    assert not marker.exists()

    assert main(["data", "check", str(tmp_path / "ds")]) == 1
    out = capsys.readouterr().out
    assert "[error]" in out and "t0/traj_data.pkl" in out and "refused to unpickle the global" in out
    assert not marker.exists()


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_numpy_pickles_of_every_protocol_still_load(tmp_path, protocol):
    position = np.cumsum(np.full((4, 2), 0.25), axis=0)
    traj_dir = tmp_path / "t"
    write_trajectory(traj_dir, frames(4), position, np.zeros(4))
    # GNM converters store yaw as arrays or lists of numpy scalars, sometimes [T, 3] positions.
    data = {"position": np.concatenate([position, np.ones((4, 1))], axis=1), "yaw": [np.float64(v) for v in (0.1, 0.2, 0.3, 0.4)]}
    (traj_dir / "traj_data.pkl").write_bytes(pickle.dumps(data, protocol=protocol))
    traj = read_trajectory(traj_dir)
    np.testing.assert_array_equal(traj.position, position)
    np.testing.assert_array_equal(traj.yaw, [0.1, 0.2, 0.3, 0.4])


def test_numpy_1x_module_paths_load(tmp_path):
    """numpy 1.x writes numpy.core.multiarray where 2.x writes numpy._core.multiarray."""
    import warnings

    position, yaw = straight(3)
    traj_dir = tmp_path / "t"
    write_trajectory(traj_dir, frames(3), position, yaw)
    raw = pickle.dumps({"position": position, "yaw": np.float64(0.5) + yaw}, protocol=2)
    if b"numpy._core.multiarray" in raw:
        raw = raw.replace(b"numpy._core.multiarray", b"numpy.core.multiarray")
    assert b"numpy.core.multiarray" in raw
    (traj_dir / "traj_data.pkl").write_bytes(raw)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy 2 warns when numpy.core is touched: it must not be
        traj = read_trajectory(traj_dir)
    np.testing.assert_array_equal(traj.yaw, [0.5, 0.5, 0.5])


def test_every_torch_load_is_weights_only():
    import ast
    from pathlib import Path

    import lwmnav

    calls = []
    for path in Path(lwmnav.__file__).parent.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "load":
                base = node.func.value
                if isinstance(base, ast.Name) and base.id in ("torch", "pickle"):
                    kw = {k.arg: k.value for k in node.keywords}
                    calls.append((path.name, base.id, getattr(kw.get("weights_only"), "value", None)))
    assert calls, "expected torch.load calls in lwmnav"
    assert all(mod == "torch" and weights_only is True for _, mod, weights_only in calls), calls
