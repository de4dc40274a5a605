"""Headless OpenGL for MiniWorld: the one place that configures pyglet before miniworld loads.

MiniWorld renders through pyglet. On a machine without a display, pyglet must be told to use
its EGL backend *before* ``pyglet.gl`` is first imported; ``PYOPENGL_PLATFORM=egl`` (which
MiniWorld's docs mention) is not enough with miniworld 2.1. Every module of ``lwmnav.sim``
that needs MiniWorld calls :func:`load_miniworld` instead of importing it directly.
"""

from __future__ import annotations

import os
import sys
import types

_HEADLESS_HINT = (
    "MiniWorld was imported before lwmnav.sim configured pyglet for headless rendering; "
    "import lwmnav.sim (or call lwmnav.sim.headless.load_miniworld()) before importing miniworld"
)


def _configure_pyglet() -> None:
    # torch's optimisers import torch._dynamo, which loads triton's LLVM; loaded after Mesa's
    # llvmpipe (its own LLVM) it segfaults the process. Loaded first, both coexist, so a
    # process may render and then train (the demo, closed-loop evaluation, the tests).
    try:
        import torch._dynamo  # noqa: F401
    except ImportError:
        pass
    os.environ.setdefault("PYGLET_HEADLESS", "true")
    # Mesa's software rasterizer (llvmpipe, what EGL gives without a GPU) hands each small
    # frame to worker threads and waits for them; rasterizing in the calling thread is ~35 %
    # faster at 64x64 and leaves the other cores to other worker processes. Output is the same.
    os.environ.setdefault("LP_NUM_THREADS", "0")
    import pyglet

    pyglet.options["headless"] = True
    # pyglet checks glGetError after every GL call by default; MiniWorld issues thousands of
    # immediate-mode calls per world rebuild, and nothing here reads those errors.
    pyglet.options["debug_gl"] = False


def load_miniworld() -> types.ModuleType:
    """Import and return ``miniworld.miniworld`` with pyglet set up for headless EGL rendering."""
    if "pyglet.gl" not in sys.modules:
        _configure_pyglet()
    import pyglet

    if not pyglet.options.get("headless") and not os.environ.get("DISPLAY"):
        raise RuntimeError(_HEADLESS_HINT)
    import miniworld.miniworld as miniworld_module

    return miniworld_module
