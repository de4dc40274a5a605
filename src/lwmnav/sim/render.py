"""Rendering a world at a pose with MiniWorld: the robot's camera, the one shared MiniWorld
scene per process, and texture upload through PIL (MiniWorld's ``Texture.load`` is patched).

The mapping from world (x, y, yaw) to MiniWorld's X/Z axes is in :mod:`lwmnav.sim.layout`.
"""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from lwmnav.sim.layout import Portal, Rect, World, miniworld_asset_dir


@dataclass(frozen=True)
class Camera:
    """A pinhole camera on the robot, looking straight ahead (no pitch).

    ``fov_deg`` is the *vertical* field of view (MiniWorld's convention); for square images
    the horizontal one is the same.
    """

    height_m: float = 0.5
    fov_deg: float = 90.0

    def horizontal_fov_deg(self, image_size: tuple[int, int]) -> float:
        width, height = image_size
        return math.degrees(2 * math.atan(math.tan(math.radians(self.fov_deg) / 2) * width / height))

    def describe(self, image_size: tuple[int, int]) -> dict[str, Any]:
        """The manifest's ``camera`` entry."""
        return {
            "height_m": self.height_m,
            "fov_deg": self.fov_deg,
            "fov_axis": "vertical",
            "horizontal_fov_deg": round(self.horizontal_fov_deg(image_size), 4),
            "pitch_deg": 0.0,
            "model": "pinhole",
            "renderer": "miniworld",
        }


# MiniWorld keeps the static scene in OpenGL display list 1, shared by every env in a process,
# and leaks memory when envs are created and closed. So each process has exactly one env,
# re-used for every world: it is rebuilt whenever a different world is rendered.
_SHARED_SCENE: Any = None


def _scene() -> Any:
    global _SHARED_SCENE
    if _SHARED_SCENE is None:
        _SHARED_SCENE = _make_scene_class(_gl_load())()
    return _SHARED_SCENE


def _gl_load() -> Any:
    from lwmnav.sim.headless import load_miniworld

    return load_miniworld()


def _load_texture_with_pil(tex_path: str) -> Any:
    """Upload a PNG as MiniWorld's ``Texture.load`` does (RGB, mipmapped, trilinear), but decode
    it with PIL: pyglet converts pixel formats with a per-pixel regex, ~0.5 s per texture.

    Rows go bottom-up, as pyglet's ``get_data`` returns them, so the texels are identical.
    """
    from ctypes import byref

    from PIL import Image
    from pyglet import gl

    rgba = np.ascontiguousarray(np.asarray(Image.open(tex_path).convert("RGBA"))[::-1])
    height, width = rgba.shape[:2]
    tex_id = gl.GLuint(0)
    gl.glGenTextures(1, byref(tex_id))
    gl.glBindTexture(gl.GL_TEXTURE_2D, tex_id)
    gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 1)
    gl.glTexImage2D(gl.GL_TEXTURE_2D, 0, gl.GL_RGB, width, height, 0, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE, rgba.ctypes.data)
    gl.glHint(gl.GL_GENERATE_MIPMAP_HINT, gl.GL_NICEST)
    gl.glGenerateMipmap(gl.GL_TEXTURE_2D)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAG_FILTER, gl.GL_LINEAR)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MIN_FILTER, gl.GL_LINEAR_MIPMAP_LINEAR)
    gl.glBindTexture(gl.GL_TEXTURE_2D, 0)
    return _UploadedTexture(gl.GL_TEXTURE_2D, tex_id.value, width, height)


@dataclass(frozen=True)
class _UploadedTexture:
    """What MiniWorld's ``Texture`` reads from a pyglet texture."""

    target: int
    id: int
    width: int
    height: int


def _make_scene_class(mw: Any) -> type:
    from miniworld.entity import Box, ImageFrame, MeshEnt
    from miniworld.opengl import FrameBuffer, Texture
    from miniworld.params import DEFAULT_PARAMS

    Texture.load = classmethod(lambda cls, tex_path: _load_texture_with_pil(tex_path))

    class StaticBox(Box):
        """A box drawn into the static display list (MiniWorld redraws plain boxes every frame)."""

        @property
        def is_static(self) -> bool:
            return True

    class Scene(mw.MiniWorldEnv):
        def __init__(self) -> None:
            self._world: World | None = None
            self._loaded_key: tuple | None = None
            self._framebuffers: dict[tuple[int, int], Any] = {}
            # MiniWorld prints a line whenever the GPU has fewer MSAA samples than it asks for.
            with contextlib.redirect_stdout(io.StringIO()):
                super().__init__(
                    obs_width=8, obs_height=8, window_width=8, window_height=8,
                    params=DEFAULT_PARAMS.no_random(), domain_rand=False,
                )

        def _gen_world(self) -> None:
            world = self._world
            if world is None:  # MiniWorldEnv.__init__ resets once before any world is given
                self.add_rect_room(0, 1, 0, 1)
                self.place_agent(pos=np.array([0.5, 0.0, 0.5]), dir=0.0)
                return
            for area in world.areas:
                r = area.rect
                room = self.add_rect_room(
                    min_x=r.min_x, max_x=r.max_x, min_z=-r.max_y, max_z=-r.min_y,
                    wall_height=area.wall_height, wall_tex=area.wall_texture,
                    floor_tex=area.floor_texture, ceil_tex=area.ceiling_texture,
                )
                for portal in area.portals:
                    edge, start, end = _portal_on_edge(r, portal)
                    room.add_portal(edge, start_pos=start, end_pos=end, max_y=min(portal.top, area.wall_height))
            for lm in world.landmarks:
                if lm.kind == "box":
                    ent = StaticBox(lm.name, size=[lm.size[0], lm.size[1], lm.size[2]])
                    self.place_entity(ent, pos=np.array([lm.x, 0.0, -lm.y]), dir=lm.yaw)
                elif lm.kind == "mesh":
                    ent = MeshEnt(lm.name, height=lm.size[1], static=True)
                    self.place_entity(ent, pos=np.array([lm.x, 0.0, -lm.y]), dir=lm.yaw)
                else:
                    if lm.name not in Texture.tex_paths:
                        # Portrait files lack the `_1` suffix Texture.get looks for.
                        Texture.tex_paths[lm.name] = [str(miniworld_asset_dir() / "textures" / f"{lm.name}.png")]
                    self.entities.append(
                        ImageFrame(pos=[lm.x, lm.size[1], -lm.y], dir=lm.yaw, tex_name=lm.name, width=lm.size[0])
                    )
            cx, cy = world.bounds.center
            self.place_agent(pos=np.array([cx, 0.0, -cy]), dir=0.0)

        def load(self, world: World) -> None:
            if self._loaded_key != world.key:
                self._world = world
                self._loaded_key = None
                self.reset(seed=0)
                self._loaded_key = world.key

        def framebuffer(self, size: tuple[int, int]) -> Any:
            if size not in self._framebuffers:
                self._framebuffers[size] = FrameBuffer(size[0], size[1], 4)
            return self._framebuffers[size]

        def render_pose(self, pose: Sequence[float], size: tuple[int, int], camera: Camera) -> np.ndarray:
            x, y, yaw = (float(v) for v in pose)
            agent = self.agent
            agent.pos = np.array([x, 0.0, -y])
            agent.dir = yaw
            agent.cam_height = camera.height_m
            agent.cam_fov_y = camera.fov_deg
            agent.cam_pitch = 0.0
            agent.cam_fwd_disp = 0.0
            return self.render_obs(self.framebuffer(size))

    return Scene


def _portal_on_edge(r: Rect, portal: Portal) -> tuple[int, float, float]:
    """MiniWorld edge index and (start, end) along it for a portal of rectangle ``r``.

    ``add_rect_room`` lists corners (max_x, max_z), (max_x, min_z), (min_x, min_z),
    (min_x, max_z); with Z = -y its edges run east (+y), north (-x), west (-y), south (+x).
    Positions are given along the edge (not as coordinates) so that a doorway spanning a whole
    edge does not trip MiniWorld's bounds check by a rounding error.
    """
    if portal.side == "east":
        edge, start, end, length = 0, portal.lo - r.min_y, portal.hi - r.min_y, r.height
    elif portal.side == "north":
        edge, start, end, length = 1, r.max_x - portal.hi, r.max_x - portal.lo, r.width
    elif portal.side == "west":
        edge, start, end, length = 2, r.max_y - portal.hi, r.max_y - portal.lo, r.height
    else:
        edge, start, end, length = 3, portal.lo - r.min_x, portal.hi - r.min_x, r.width
    return edge, max(0.0, start), min(length, end)


def _normalize_size(image_size: int | Sequence[int]) -> tuple[int, int]:
    if isinstance(image_size, int):
        return (image_size, image_size)
    width, height = (int(v) for v in image_size)
    return (width, height)


class Renderer:
    """Renders a world from any robot pose: ``render((x, y, yaw)) -> uint8 [H, W, 3]``.

    Deterministic: the same world and pose give the same bytes, whatever was rendered before.
    All renderers of a process share one MiniWorld scene, rebuilt when the world changes
    (~50 ms once textures are loaded), so alternate between worlds sparingly. A process that
    has rendered must not ``fork`` (the child hangs in OpenGL); start workers with ``spawn``.
    """

    def __init__(self, world: World, image_size: int | Sequence[int] = 64, camera: Camera | None = None):
        self.world = world
        self.image_size = _normalize_size(image_size)
        self.camera = camera or Camera()

    def render(self, pose: Sequence[float]) -> np.ndarray:
        scene = _scene()
        scene.load(self.world)
        return scene.render_pose(pose, self.image_size, self.camera)

    def miniworld_wall_segments(self) -> np.ndarray:
        """MiniWorld's own collision segments for this world, in world (x, y): [N, 2, 2]."""
        scene = _scene()
        scene.load(self.world)
        segs = np.asarray(scene.wall_segs, dtype=np.float64)
        return np.stack([segs[:, :, 0], -segs[:, :, 2]], axis=-1)


def render(world: World, pose: Sequence[float], image_size: int | Sequence[int] = 64, camera: Camera | None = None) -> np.ndarray:
    """One image of ``world`` seen from ``pose`` = (x, y, yaw)."""
    return Renderer(world, image_size, camera).render(pose)
