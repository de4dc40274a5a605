"""Procedural floor plans: world seeds, the generator's config, geometry (rooms, corridors,
doorways, walls, landmarks) and :class:`World` with its clearance queries.

Frame convention
----------------
World coordinates are ``(x, y)`` in metres on the floor plane, with ``yaw`` in radians
counter-clockwise from +x, so a robot at yaw θ moving forward by ``d`` changes ``(x, y)`` by
``d·(cos θ, sin θ)`` and "x forward, y left" holds in its own frame (design.md §1). MiniWorld is
y-up with the floor in its X/Z plane and ``dir_vec = (cos dir, 0, -sin dir)``; the mapping is

    MiniWorld X = x,   MiniWorld Z = -y,   MiniWorld dir = yaw,

which keeps both frames right-handed: increasing yaw turns the camera to the left (the scene
slides right in the image), and an object on the robot's left appears in the left half.

Layout
------
A world is a set of axis-aligned rectangles ("areas"): rooms placed in the slots of a coarse
lattice, grown as a random spanning tree (plus a few loops), and corridors joining rooms in
neighbouring slots through doorways. Walls are the rectangle edges minus the doorways, so the
floor plan's boundary is exactly its walls. Rooms get distinct wall/floor textures and static
landmarks (boxes, furniture meshes, pictures on the walls). The geometry is plain numpy and
needs no OpenGL; :class:`lwmnav.sim.render.Renderer` turns it into a MiniWorld scene.

Over 600 lines because the geometry types, :class:`World` (about 140 lines of clearance and
line-of-sight queries) and the generator that builds them share the frame convention above and
are read together.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from lwmnav.config import ConfigError, field
from lwmnav.sim.navgrid import CLEARANCE_CAP_M, ClearanceGrid, NavGrid

# ---------------------------------------------------------------------------------------
# Seeds: training and held-out worlds never share one.

TRAIN_SEED_COUNT = 1_000_000
HELD_OUT_SEED_START = TRAIN_SEED_COUNT


def train_world_seed(index: int) -> int:
    """Seed of the ``index``-th training world (training seeds are 0 … 999 999)."""
    if not 0 <= index < TRAIN_SEED_COUNT:
        raise ValueError(f"training world index must be in [0, {TRAIN_SEED_COUNT}). Got {index}")
    return int(index)


def held_out_world_seed(index: int) -> int:
    """Seed of the ``index``-th held-out world (held-out seeds are ≥ 1 000 000)."""
    if index < 0:
        raise ValueError(f"held-out world index must be ≥ 0. Got {index}")
    return HELD_OUT_SEED_START + int(index)


def is_held_out_seed(seed: int) -> bool:
    return seed >= HELD_OUT_SEED_START


# ---------------------------------------------------------------------------------------
# Generator config


@dataclass
class WorldConfig:
    """How procedural worlds are laid out. Every world is a function of (seed, this config).

    Attributes:
        min_rooms: fewest rooms in a world.
        max_rooms: most rooms in a world (the lattice grows with it: 4 rooms ≈ 25 m across,
            12 rooms ≈ 40 m).
        slot_size_m: pitch of the lattice rooms are placed on; a room plus its corridors fit
            in one slot, so corridors are ``slot_size_m - room size`` long.
        room_size_m: [min, max] side length of a room.
        min_corridor_length_m: shortest corridor between two neighbouring rooms.
        corridor_width_m: [min, max] corridor (and doorway) width.
        loop_probability: chance that two neighbouring rooms not joined by the spanning tree
            still get a corridor (loops make several routes between places).
        objects_per_room: [min, max] free-standing landmarks (boxes, furniture) per room.
        pictures_per_room: [min, max] pictures hung on a room's walls.
        object_clearance_m: free gap kept between a landmark and walls or other landmarks;
            a robot narrower than this can always drive around every landmark.
        room_height_m: [min, max] room wall height.
        corridor_height_m: corridor wall height (doorways are this tall).
        grid_cell_m: cell size of the clearance/navigation grid (0.1–0.25 m).
    """

    min_rooms: int = field(4, help="fewest rooms in a world")
    max_rooms: int = field(12, help="most rooms in a world")
    slot_size_m: float = field(8.5, help="pitch (m) of the lattice rooms are placed on")
    room_size_m: tuple[float, float] = field((3.5, 6.5), help="[min, max] side length (m) of a room")
    min_corridor_length_m: float = field(1.0, help="shortest corridor (m) between neighbouring rooms")
    corridor_width_m: tuple[float, float] = field((1.2, 2.0), help="[min, max] corridor and doorway width (m)")
    loop_probability: float = field(0.3, help="chance that neighbouring rooms not joined by the spanning tree get a corridor")
    objects_per_room: tuple[int, int] = field((1, 3), help="[min, max] free-standing landmarks per room")
    pictures_per_room: tuple[int, int] = field((1, 3), help="[min, max] pictures on a room's walls")
    object_clearance_m: float = field(0.9, help="free gap (m) kept around landmarks; robots narrower than this always pass")
    room_height_m: tuple[float, float] = field((2.6, 3.2), help="[min, max] room wall height (m)")
    corridor_height_m: float = field(2.5, help="corridor wall and doorway height (m)")
    grid_cell_m: float = field(0.1, help="cell size (m) of the clearance/navigation grid, 0.1-0.25")

    def __post_init__(self) -> None:
        if self.min_rooms < 2:
            raise ConfigError(f"`min_rooms` must be ≥ 2. Got {self.min_rooms}")
        if self.max_rooms < self.min_rooms:
            raise ConfigError(f"`max_rooms` must be ≥ `min_rooms` ({self.min_rooms}). Got {self.max_rooms}")
        lo, hi = self.room_size_m
        door_lo, door_hi = self.corridor_width_m
        if not 0 < door_lo <= door_hi:
            raise ConfigError(f"`corridor_width_m` must be [min, max] with 0 < min ≤ max. Got {list(self.corridor_width_m)}")
        if not door_hi + 2 * _DOOR_MARGIN_M <= lo <= hi:
            raise ConfigError(
                f"`room_size_m` must be [min, max] with min ≥ widest corridor + {2 * _DOOR_MARGIN_M} m "
                f"({door_hi + 2 * _DOOR_MARGIN_M:.2f}) and min ≤ max. Got {list(self.room_size_m)}"
            )
        if self.min_corridor_length_m <= 0:
            raise ConfigError(f"`min_corridor_length_m` must be > 0. Got {self.min_corridor_length_m}")
        if hi + self.min_corridor_length_m > self.slot_size_m:
            raise ConfigError(
                f"`slot_size_m` must be ≥ largest room + shortest corridor ({hi + self.min_corridor_length_m:.2f}). "
                f"Got {self.slot_size_m}"
            )
        if not 0 <= self.loop_probability <= 1:
            raise ConfigError(f"`loop_probability` must be in [0, 1]. Got {self.loop_probability}")
        for name in ("objects_per_room", "pictures_per_room"):
            a, b = getattr(self, name)
            if not 0 <= a <= b:
                raise ConfigError(f"`{name}` must be [min, max] with 0 ≤ min ≤ max. Got {[a, b]}")
        if self.object_clearance_m <= 0:
            raise ConfigError(f"`object_clearance_m` must be > 0. Got {self.object_clearance_m}")
        h_lo, h_hi = self.room_height_m
        if not self.corridor_height_m < h_lo <= h_hi:
            raise ConfigError(
                f"`room_height_m` must be [min, max] with `corridor_height_m` ({self.corridor_height_m}) < min ≤ max. "
                f"Got {list(self.room_height_m)}"
            )
        if self.corridor_height_m < 2.1:
            raise ConfigError(f"`corridor_height_m` must be ≥ 2.1 (pictures hang up to 2.1 m). Got {self.corridor_height_m}")
        if not 0.05 <= self.grid_cell_m <= 0.25:
            raise ConfigError(f"`grid_cell_m` must be in [0.05, 0.25]. Got {self.grid_cell_m}")


# A doorway keeps this much wall on either side, so corridors never meet a room at its corner.
_DOOR_MARGIN_M = 0.3

# MiniWorld textures (``textures/<name>_1.png``); each room draws a distinct wall texture.
WALL_TEXTURES = (
    "brick_wall", "cinder_blocks", "concrete", "drywall", "stucco", "wood",
    "wood_planks", "marble", "metal_grill", "cardboard", "rock", "concrete_tiles",
)
FLOOR_TEXTURES = ("floor_tiles_bw", "concrete_tiles", "wood_planks", "wood", "asphalt", "marble", "concrete", "grass", "rock")
CEILING_TEXTURES = ("ceiling_tiles", "ceiling_tile_noborder", "concrete_tiles", "white")
CORRIDOR_STYLES = (
    ("drywall", "concrete_tiles", "ceiling_tiles"),
    ("concrete", "floor_tiles_bw", "ceiling_tile_noborder"),
    ("stucco", "asphalt", "white"),
)
BOX_COLORS = ("blue", "green", "grey", "purple", "red", "yellow")
# MiniWorld mesh → (reference height m, footprint radius m at that height). The radius is
# MiniWorld's own bounding circle for the mesh (``MeshEnt.radius``), rounded up to the mm;
# tests check the table against MiniWorld. Only meshes that render cheaply on a software
# rasterizer: eleven duckies, office chairs or medkits in a world each cost 30-60 % of the
# frame rate (measured with llvmpipe at 64x64), these 5-30 %.
MESH_LANDMARKS = {
    "barrel": (1.0, 0.490),
    "cone": (0.7, 0.315),
    "office_desk": (0.8, 0.469),
    "potion": (0.5, 0.181),
    "tree_pine": (1.6, 0.641),
}
# Share of free-standing landmarks that are boxes (the cheapest to render) rather than meshes.
_BOX_SHARE = 0.6

SIDES = ("east", "north", "west", "south")
# Direction a picture on each wall faces (into the room), as a yaw.
_FACING_YAW = {"east": math.pi, "north": -math.pi / 2, "west": 0.0, "south": math.pi / 2}


def miniworld_asset_dir() -> Path:
    """MiniWorld's package folder, found without importing it (importing needs OpenGL)."""
    spec = importlib.util.find_spec("miniworld")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("the `miniworld` package is not installed (pip install miniworld==2.1.0)")
    return Path(list(spec.submodule_search_locations)[0])


def portrait_textures() -> list[str]:
    """Names (``portraits/<file stem>``) of MiniWorld's portrait images, sorted."""
    folder = miniworld_asset_dir() / "textures" / "portraits"
    return sorted(f"portraits/{p.stem}" for p in folder.glob("*.png"))


# ---------------------------------------------------------------------------------------
# Geometry


@dataclass(frozen=True)
class Rect:
    min_x: float
    min_y: float
    max_x: float
    max_y: float

    @property
    def width(self) -> float:
        return self.max_x - self.min_x

    @property
    def height(self) -> float:
        return self.max_y - self.min_y

    @property
    def center(self) -> tuple[float, float]:
        return ((self.min_x + self.max_x) / 2, (self.min_y + self.max_y) / 2)

    def contains(self, x: float, y: float) -> bool:
        return self.min_x <= x <= self.max_x and self.min_y <= y <= self.max_y

    def side_extent(self, side: str) -> tuple[float, float]:
        """The interval a wall spans: along y for east/west walls, along x for north/south."""
        return (self.min_y, self.max_y) if side in ("east", "west") else (self.min_x, self.max_x)

    def side_points(self, side: str, lo: float, hi: float) -> tuple[tuple[float, float], tuple[float, float]]:
        if side == "east":
            return (self.max_x, lo), (self.max_x, hi)
        if side == "west":
            return (self.min_x, lo), (self.min_x, hi)
        if side == "north":
            return (lo, self.max_y), (hi, self.max_y)
        return (lo, self.min_y), (hi, self.min_y)


@dataclass(frozen=True)
class Portal:
    """An opening in one wall of an area: ``[lo, hi]`` along the wall, ``top`` metres high."""

    side: str
    lo: float
    hi: float
    top: float


@dataclass(frozen=True)
class Area:
    """A room or a corridor: an axis-aligned rectangle with walls, textures and doorways."""

    kind: str  # "room" or "corridor"
    rect: Rect
    wall_height: float
    wall_texture: str
    floor_texture: str
    ceiling_texture: str
    portals: tuple[Portal, ...] = ()


@dataclass(frozen=True)
class Landmark:
    """A static object. ``kind`` is "box", "mesh" or "picture".

    ``name`` is the box colour, the MiniWorld mesh name, or the picture texture. ``radius`` is
    the collision footprint (0 for pictures, which hang flat on a wall). ``size`` is
    (length along yaw, height, width) for boxes, (0, height, 0) for meshes, and
    (width, height of its centre above the floor, 0) for pictures.
    """

    kind: str
    name: str
    x: float
    y: float
    yaw: float
    radius: float
    size: tuple[float, float, float]
    area: int


def _point_segment_distance(px: np.ndarray, py: np.ndarray, seg: np.ndarray) -> np.ndarray:
    (ax, ay), (bx, by) = seg
    dx, dy = bx - ax, by - ay
    t = np.clip(((px - ax) * dx + (py - ay) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
    return np.hypot(px - (ax + t * dx), py - (ay + t * dy))


def _rect_distance(rect: Rect, min_x: float, min_y: float, max_x: float, max_y: float) -> float:
    """Distance between an axis-aligned rectangle and an axis-aligned box (0 if they touch)."""
    dx = max(0.0, rect.min_x - max_x, min_x - rect.max_x)
    dy = max(0.0, rect.min_y - max_y, min_y - rect.max_y)
    return math.hypot(dx, dy)


def wall_segments(areas: Sequence[Area]) -> np.ndarray:
    """Ground-level wall segments [N, 2, 2]: every area edge minus its doorways."""
    segments = []
    for area in areas:
        for side in SIDES:
            start, end = area.rect.side_extent(side)
            cursor = start
            for portal in sorted((p for p in area.portals if p.side == side), key=lambda p: p.lo):
                if portal.lo > cursor:
                    segments.append(area.rect.side_points(side, cursor, portal.lo))
                cursor = max(cursor, portal.hi)
            if cursor < end:
                segments.append(area.rect.side_points(side, cursor, end))
    return np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)


class World:
    """The geometry of one world: areas, walls and landmarks, with clearance queries.

    Built by :func:`generate_world` (or directly, for hand-made test scenes).
    """

    def __init__(self, seed: int, config: WorldConfig, areas: Sequence[Area], landmarks: Sequence[Landmark]):
        self.seed = int(seed)
        self.config = config
        self.areas = tuple(areas)
        self.landmarks = tuple(landmarks)
        self.walls = wall_segments(self.areas)
        rects = [a.rect for a in self.areas]
        self.bounds = Rect(
            min(r.min_x for r in rects), min(r.min_y for r in rects), max(r.max_x for r in rects), max(r.max_y for r in rects)
        )
        self._rects = np.array([[r.min_x, r.min_y, r.max_x, r.max_y] for r in rects], dtype=np.float64)
        self._obstacles = np.array(
            [[lm.x, lm.y, lm.radius] for lm in self.landmarks if lm.radius > 0], dtype=np.float64
        ).reshape(-1, 3)
        # Per area: the walls and landmark footprints within CLEARANCE_CAP_M of it, so an exact
        # clearance query looks at a handful of segments rather than the whole world.
        self._near_walls: list[np.ndarray] = []
        self._near_obstacles: list[np.ndarray] = []
        for rect in rects:
            near = [
                s for s in self.walls
                if _rect_distance(rect, min(s[0, 0], s[1, 0]), min(s[0, 1], s[1, 1]), max(s[0, 0], s[1, 0]), max(s[0, 1], s[1, 1]))
                < CLEARANCE_CAP_M
            ]
            self._near_walls.append(np.asarray(near, dtype=np.float64).reshape(-1, 2, 2))
            obstacles = [o for o in self._obstacles if _rect_distance(rect, o[0], o[1], o[0], o[1]) - o[2] < CLEARANCE_CAP_M]
            self._near_obstacles.append(np.asarray(obstacles, dtype=np.float64).reshape(-1, 3))
        self._nav_grids: dict[tuple[float, float], Any] = {}

    @cached_property
    def key(self) -> tuple:
        """Identifies the geometry: two worlds with the same key are identical."""
        return (self.seed, dataclasses.astuple(self.config), self.areas, self.landmarks)

    @property
    def rooms(self) -> list[Area]:
        return [a for a in self.areas if a.kind == "room"]

    def area_at(self, x: float, y: float) -> int | None:
        r = self._rects
        inside = np.flatnonzero((r[:, 0] <= x) & (x <= r[:, 2]) & (r[:, 1] <= y) & (y <= r[:, 3]))
        return int(inside[0]) if inside.size else None

    def on_floor(self, x: float, y: float) -> bool:
        return self.area_at(x, y) is not None

    def clearance(self, x: float, y: float) -> float:
        """Exact distance from (x, y) to the nearest wall or landmark footprint, capped at
        ``CLEARANCE_CAP_M``; -1 off the floor, negative inside a landmark."""
        area = self.area_at(x, y)
        if area is None:
            return -1.0
        best = CLEARANCE_CAP_M
        segs = self._near_walls[area]
        if len(segs):
            # All segments at once: this runs for every query near a wall (a robot sliding along one).
            best = min(best, float(_point_segment_distance(np.float64(x), np.float64(y), segs.transpose(1, 2, 0)).min()))
        obstacles = self._near_obstacles[area]
        if obstacles.size:
            best = min(best, float((np.hypot(obstacles[:, 0] - x, obstacles[:, 1] - y) - obstacles[:, 2]).min()))
        return best

    @cached_property
    def clearance_grid(self) -> ClearanceGrid:
        cell = self.config.grid_cell_m
        b = self.bounds
        origin_x, origin_y = b.min_x - cell, b.min_y - cell
        nx = int(math.ceil(b.width / cell)) + 2
        ny = int(math.ceil(b.height / cell)) + 2
        values = np.full((ny, nx), -1.0)
        xs = origin_x + (np.arange(nx) + 0.5) * cell
        ys = origin_y + (np.arange(ny) + 0.5) * cell
        for index, area in enumerate(self.areas):
            r = area.rect
            j0, j1 = int(math.ceil((r.min_x - origin_x) / cell - 0.5)), int(math.floor((r.max_x - origin_x) / cell - 0.5))
            i0, i1 = int(math.ceil((r.min_y - origin_y) / cell - 0.5)), int(math.floor((r.max_y - origin_y) / cell - 0.5))
            if j1 < j0 or i1 < i0:
                continue
            gx, gy = np.meshgrid(xs[j0 : j1 + 1], ys[i0 : i1 + 1])
            d = np.full(gx.shape, CLEARANCE_CAP_M)
            for seg in self._near_walls[index]:
                np.minimum(d, _point_segment_distance(gx, gy, seg), out=d)
            for ox, oy, radius in self._near_obstacles[index]:
                np.minimum(d, np.hypot(gx - ox, gy - oy) - radius, out=d)
            block = values[i0 : i1 + 1, j0 : j1 + 1]
            np.maximum(block, d, out=block)
        return ClearanceGrid(origin_x, origin_y, cell, values)

    def line_of_sight(self, a: Sequence[float], b: Sequence[float]) -> bool:
        """Whether the straight line from ``a`` to ``b`` (x, y) crosses no wall and no landmark
        footprint: a camera at ``a`` could see ``b`` if it looked that way. Landmarks occlude
        whatever their height (a conservative reading for the benchmark's goal classes)."""
        ax, ay, bx, by = float(a[0]), float(a[1]), float(b[0]), float(b[1])
        if len(self.walls):
            p, q = self.walls[:, 0], self.walls[:, 1]
            d = np.array([bx - ax, by - ay])
            e = q - p
            denom = d[0] * e[:, 1] - d[1] * e[:, 0]
            rel = p - np.array([ax, ay])
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (rel[:, 0] * e[:, 1] - rel[:, 1] * e[:, 0]) / denom  # along a → b
                u = (rel[:, 0] * d[1] - rel[:, 1] * d[0]) / denom  # along the wall
            if np.any((np.abs(denom) > 1e-12) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)):
                return False
        solid = [lm for lm in self.landmarks if lm.radius > 0]
        if solid:
            centres = np.array([[lm.x, lm.y] for lm in solid])
            radii = np.array([lm.radius for lm in solid])
            if (ax, ay) == (bx, by):
                gap = np.hypot(centres[:, 0] - ax, centres[:, 1] - ay)
            else:
                gap = _point_segment_distance(centres[:, 0], centres[:, 1], np.array([[ax, ay], [bx, by]]))
            if np.any(gap < radii):
                return False
        return True

    def disc_free(self, x: float, y: float, radius: float) -> bool:
        """Whether a disc of ``radius`` at (x, y) lies on the floor, clear of walls and landmarks."""
        grid = self.clearance_grid
        i = int((y - grid.origin_y) / grid.cell)
        j = int((x - grid.origin_x) / grid.cell)
        ny, nx = grid.values.shape
        if 0 <= i < ny and 0 <= j < nx:
            # Clearance is 1-Lipschitz, so the cell centre's value minus the distance to it is a
            # lower bound; most queries are settled here without touching the walls.
            cx = grid.origin_x + (j + 0.5) * grid.cell
            cy = grid.origin_y + (i + 0.5) * grid.cell
            if grid.values[i, j] - math.hypot(x - cx, y - cy) >= radius:
                return True
        return self.clearance(x, y) >= radius

    def nav_grid(self, robot_radius: float, margin_m: float = 0.05) -> "NavGrid":
        """The navigation grid for a robot of ``robot_radius`` (cached per radius and margin)."""
        key = (float(robot_radius), float(margin_m))
        if key not in self._nav_grids:
            self._nav_grids[key] = NavGrid(self.clearance_grid, robot_radius, margin_m)
        return self._nav_grids[key]


# ---------------------------------------------------------------------------------------
# Procedural generation


def _uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi)) if hi > lo else float(lo)


def generate_world(seed: int, config: WorldConfig | None = None) -> World:
    """The world of ``seed``: the same seed and config give the same world (same package versions)."""
    config = config or WorldConfig()
    if seed < 0:
        raise ValueError(f"world seed must be ≥ 0. Got {seed}")
    rng = np.random.default_rng(seed)
    n_rooms = int(rng.integers(config.min_rooms, config.max_rooms + 1))
    slots_wanted = int(math.ceil(1.5 * n_rooms))
    cols = max(2, int(math.ceil(math.sqrt(slots_wanted))))
    rows = max(2, int(math.ceil(slots_wanted / cols)))

    # Rooms on lattice slots, grown as a random spanning tree so every room is reachable.
    start = (int(rng.integers(cols)), int(rng.integers(rows)))
    slots = [start]
    taken = {start}
    links: list[tuple[tuple[int, int], tuple[int, int]]] = []

    def neighbours(slot: tuple[int, int]) -> list[tuple[int, int]]:
        c, r = slot
        return [(c + dc, r + dr) for dc, dr in ((1, 0), (0, 1), (-1, 0), (0, -1)) if 0 <= c + dc < cols and 0 <= r + dr < rows]

    while len(slots) < n_rooms:
        frontier = sorted({(a, b) for a in slots for b in neighbours(a) if b not in taken})
        a, b = frontier[int(rng.integers(len(frontier)))]
        slots.append(b)
        taken.add(b)
        links.append((a, b))
    linked = {frozenset(link) for link in links}
    for a in sorted(taken):
        for b in neighbours(a):
            if b in taken and a < b and frozenset((a, b)) not in linked and rng.random() < config.loop_probability:
                links.append((a, b))
                linked.add(frozenset((a, b)))

    pitch = config.slot_size_m
    door_hi = config.corridor_width_m[1]
    band = door_hi / 2 + _DOOR_MARGIN_M
    room_rects: dict[tuple[int, int], Rect] = {}
    for slot in slots:
        cx, cy = slot[0] * pitch, slot[1] * pitch
        w = _uniform(rng, *config.room_size_m)
        h = _uniform(rng, *config.room_size_m)
        # Every room covers its slot's centre lines (± band), so neighbours in a row or column
        # always share a stretch of facing wall wide enough for a doorway.
        jx = max(0.0, min((pitch - w - config.min_corridor_length_m) / 2, w / 2 - band))
        jy = max(0.0, min((pitch - h - config.min_corridor_length_m) / 2, h / 2 - band))
        ox, oy = _uniform(rng, -jx, jx), _uniform(rng, -jy, jy)
        room_rects[slot] = Rect(cx + ox - w / 2, cy + oy - h / 2, cx + ox + w / 2, cy + oy + h / 2)

    # Distinct wall textures per room (and distinct wall/floor pairs when there are more
    # rooms than wall textures); all corridors of a world share one style.
    wall_order = [WALL_TEXTURES[k] for k in rng.permutation(len(WALL_TEXTURES))]
    floor_order = [FLOOR_TEXTURES[k] for k in rng.permutation(len(FLOOR_TEXTURES))]
    corridor_style = CORRIDOR_STYLES[int(rng.integers(len(CORRIDOR_STYLES)))]
    portals: dict[int, list[Portal]] = {}
    areas_spec: list[dict[str, Any]] = []
    room_index = {}
    for k, slot in enumerate(slots):
        wall = wall_order[k % len(wall_order)]
        floor = floor_order[(k + k // len(wall_order)) % len(floor_order)]
        if floor == wall:
            floor = floor_order[(k + 1 + k // len(wall_order)) % len(floor_order)]
        areas_spec.append(
            dict(
                kind="room",
                rect=room_rects[slot],
                wall_height=_uniform(rng, *config.room_height_m),
                wall_texture=wall,
                floor_texture=floor,
                ceiling_texture=CEILING_TEXTURES[int(rng.integers(len(CEILING_TEXTURES)))],
            )
        )
        room_index[slot] = k
        portals[k] = []

    for a, b in sorted(links, key=lambda link: tuple(sorted(link))):
        a, b = sorted((a, b))  # a is west of / south of b
        ra, rb = room_rects[a], room_rects[b]
        horizontal = a[1] == b[1]
        if horizontal:
            lo, hi = max(ra.min_y, rb.min_y) + _DOOR_MARGIN_M, min(ra.max_y, rb.max_y) - _DOOR_MARGIN_M
        else:
            lo, hi = max(ra.min_x, rb.min_x) + _DOOR_MARGIN_M, min(ra.max_x, rb.max_x) - _DOOR_MARGIN_M
        width = min(_uniform(rng, *config.corridor_width_m), hi - lo)
        mid = _uniform(rng, lo + width / 2, hi - width / 2)
        d0, d1 = mid - width / 2, mid + width / 2
        top = config.corridor_height_m
        if horizontal:
            rect = Rect(ra.max_x, d0, rb.min_x, d1)
            side_a, side_b, ends = "east", "west", ("west", "east")
        else:
            rect = Rect(d0, ra.max_y, d1, rb.min_y)
            side_a, side_b, ends = "north", "south", ("south", "north")
        portals[room_index[a]].append(Portal(side_a, d0, d1, top))
        portals[room_index[b]].append(Portal(side_b, d0, d1, top))
        corridor_portals = tuple(Portal(side, *rect.side_extent(side), top) for side in ends)
        wall, floor, ceiling = corridor_style
        areas_spec.append(
            dict(kind="corridor", rect=rect, wall_height=top, wall_texture=wall, floor_texture=floor, ceiling_texture=ceiling)
        )
        portals[len(areas_spec) - 1] = list(corridor_portals)

    areas = [Area(portals=tuple(portals[k]), **spec) for k, spec in enumerate(areas_spec)]
    landmarks = _place_landmarks(rng, config, areas)
    return World(seed, config, areas, landmarks)


def _place_landmarks(rng: np.random.Generator, config: WorldConfig, areas: Sequence[Area]) -> list[Landmark]:
    landmarks: list[Landmark] = []
    portraits = portrait_textures()
    portrait_order = [portraits[k] for k in rng.permutation(len(portraits))] if portraits else []
    mesh_names = sorted(MESH_LANDMARKS)
    clearance = config.object_clearance_m
    for index, area in enumerate(areas):
        if area.kind != "room":
            continue
        rect = area.rect
        placed: list[Landmark] = []
        for _ in range(int(rng.integers(config.objects_per_room[0], config.objects_per_room[1] + 1))):
            if rng.random() < _BOX_SHARE:
                length, height, width = _uniform(rng, 0.4, 1.0), _uniform(rng, 0.4, 1.2), _uniform(rng, 0.4, 1.0)
                kind, name = "box", BOX_COLORS[int(rng.integers(len(BOX_COLORS)))]
                radius = math.hypot(length, width) / 2
                size = (length, height, width)
            else:
                kind, name = "mesh", mesh_names[int(rng.integers(len(mesh_names)))]
                ref_height, ref_radius = MESH_LANDMARKS[name]
                scale = _uniform(rng, 0.9, 1.2)
                radius, size = ref_radius * scale, (0.0, ref_height * scale, 0.0)
            yaw = _uniform(rng, -math.pi, math.pi)
            # Far enough from walls and from each other that a gap of `clearance` remains all
            # around: free space stays connected and doorways stay open.
            margin = radius + clearance
            if rect.width <= 2 * margin or rect.height <= 2 * margin:
                continue
            for _attempt in range(20):
                x = _uniform(rng, rect.min_x + margin, rect.max_x - margin)
                y = _uniform(rng, rect.min_y + margin, rect.max_y - margin)
                if all(math.hypot(x - o.x, y - o.y) >= radius + o.radius + clearance for o in placed):
                    placed.append(Landmark(kind, name, x, y, yaw, radius, size, index))
                    break
        landmarks.extend(placed)

        hung: dict[str, list[tuple[float, float]]] = {side: [] for side in SIDES}
        for _ in range(int(rng.integers(config.pictures_per_room[0], config.pictures_per_room[1] + 1))):
            if not portrait_order:
                break
            side = SIDES[int(rng.integers(len(SIDES)))]
            width = _uniform(rng, 0.6, 1.1)
            start, end = rect.side_extent(side)
            blocked = [(p.lo, p.hi) for p in area.portals if p.side == side] + hung[side]
            for _attempt in range(10):
                centre = _uniform(rng, start + 0.2 + width / 2, end - 0.2 - width / 2)
                lo, hi = centre - width / 2, centre + width / 2
                if all(hi + 0.2 <= b_lo or lo - 0.2 >= b_hi for b_lo, b_hi in blocked):
                    hung[side].append((lo, hi))
                    (x, y), _ = rect.side_points(side, centre, centre)
                    elevation = _uniform(rng, 1.0, 1.5)
                    name = portrait_order[len(landmarks) % len(portrait_order)]
                    landmarks.append(Landmark("picture", name, x, y, _FACING_YAW[side], 0.0, (width, elevation, 0.0), index))
                    break
    return landmarks
