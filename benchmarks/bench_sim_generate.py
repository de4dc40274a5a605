"""How fast `lwmnav sim generate` writes keyframes on this machine.

For 64x64 and 96x96 images: keyframes/s of one process (in-process, warm: textures and meshes
already loaded), of two spawned worker processes (end to end, including their start-up),
and the share of a keyframe's time spent rendering. Medians over a few repeats.

    .venv/bin/python benchmarks/bench_sim_generate.py [--repeats 3]

Takes about a minute on 2 cores.
"""

from __future__ import annotations

import argparse
import io
import os
import platform
import shutil
import statistics
import tempfile
import time
from contextlib import redirect_stdout
from pathlib import Path

from common import cpu_model

from lwmnav.data.trajectory import list_trajectory_dirs, read_traj_data
from lwmnav.sim import GenerateConfig, Renderer, generate_dataset, generate_world

WORK = dict(worlds=6, trajectories=2, length_m=40.0, seed=0, progress=False)


def gl_renderer() -> str:
    from pyglet.gl import gl_info

    return f"{gl_info.get_renderer()} ({gl_info.get_version()})"


def generate_rate(size: int, workers: int, scratch: Path) -> tuple[float, int]:
    out = scratch / f"s{size}_w{workers}"
    shutil.rmtree(out, ignore_errors=True)
    cfg = GenerateConfig(out=str(out), image_size=size, workers=workers, **WORK)
    with redirect_stdout(io.StringIO()):
        summary = generate_dataset(cfg)
    shutil.rmtree(out)
    return summary["keyframes"] / summary["seconds"], summary["keyframes"]


def worker_startup_seconds(size: int, scratch: Path) -> float:
    """Seconds a 2-worker run takes when it has (almost) nothing to write: pool start-up."""
    out = scratch / "startup"
    shutil.rmtree(out, ignore_errors=True)
    cfg = GenerateConfig(out=str(out), image_size=size, workers=2, worlds=2, trajectories=1, length_m=0.2, progress=False)
    with redirect_stdout(io.StringIO()):
        summary = generate_dataset(cfg)
    shutil.rmtree(out)
    return summary["seconds"]


def render_rate(size: int, scratch: Path) -> float:
    """Frames/s of rendering alone, at the poses of a generated trajectory."""
    out = scratch / "poses"
    shutil.rmtree(out, ignore_errors=True)
    cfg = GenerateConfig(out=str(out), image_size=32, worlds=1, trajectories=1, length_m=40.0, progress=False)
    with redirect_stdout(io.StringIO()):
        generate_dataset(cfg)
    position, yaw = read_traj_data(list_trajectory_dirs(out)[0])
    renderer = Renderer(generate_world(cfg.world_seeds()[0], cfg.world), size, cfg.camera)
    renderer.render((position[0, 0], position[0, 1], yaw[0]))
    started = time.perf_counter()
    for (x, y), theta in zip(position, yaw):
        renderer.render((x, y, theta))
    shutil.rmtree(out)
    return len(yaw) / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    started = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_sim_") as tmp:
        scratch = Path(tmp)
        generate_rate(64, 1, scratch)  # warm-up: loads textures and meshes in this process
        renderer_name = gl_renderer()
        for size in (64, 96):
            one = [generate_rate(size, 1, scratch) for _ in range(args.repeats)]
            two = [generate_rate(size, 2, scratch) for _ in range(args.repeats)]
            startup = [worker_startup_seconds(size, scratch) for _ in range(args.repeats)]
            render = [render_rate(size, scratch) for _ in range(args.repeats)]
            rows.append((size, one, two, startup, render))
    keyframes = rows[0][1][0][1]
    print()
    print(f"machine   {cpu_model()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}")
    print(f"renderer  {renderer_name}; LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', 'unset')}")
    print(f"config    {WORK['worlds']} worlds x {WORK['trajectories']} trajectories x {WORK['length_m']:.0f} m "
          f"= {keyframes} keyframes per run, default world/explore settings, JPEG q95; "
          f"median of {args.repeats} runs")
    print()
    header = (
        f"{'image':>7} | {'1 process kf/s':>14} | {'2 workers kf/s':>14} | {'2w / 1p':>7} | {'2w start-up s':>13} | "
        f"{'2w excl. start-up':>17} | {'render-only fps':>15} | {'render share':>12}"
    )
    print(header)
    print("-" * len(header))
    for size, one, two, startup, render in rows:
        one_rate = statistics.median(r for r, _ in one)
        two_rate = statistics.median(r for r, _ in two)
        startup_s = statistics.median(startup)
        steady = keyframes / max(keyframes / two_rate - startup_s, 1e-9)
        render_fps = statistics.median(render)
        print(
            f"{size:>3}x{size:<3} | {one_rate:>14.0f} | {two_rate:>14.0f} | {two_rate / one_rate:>7.2f} | {startup_s:>13.1f} | "
            f"{steady:>10.0f} ({steady / one_rate:.2f}x) | {render_fps:>15.0f} | {one_rate / render_fps:>11.0%}"
        )
    print()
    print("1 process: in-process, warm (textures loaded). 2 workers: spawned processes, end to end;")
    print("start-up: a 2-worker run with ~nothing to write (imports, OpenGL contexts, textures), subtracted")
    print("in 'excl. start-up'. render share: fraction of a keyframe's time spent rendering (the rest is")
    print(f"exploration, JPEG encoding, file writes). total {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
