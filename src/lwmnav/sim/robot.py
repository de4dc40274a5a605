"""The robot: a disc with unicycle kinematics that walls and landmarks stop (or slide it along)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from lwmnav.actions import wrap_heading as wrap_angle  # the simulator's name for it
from lwmnav.sim.layout import World


@dataclass
class StepResult:
    collided: bool
    distance_m: float


class Robot:
    """A disc robot with unicycle kinematics that cannot pass through walls or landmarks.

    :meth:`step` integrates (v, ω) exactly along arcs in sub-steps of at most
    ``max_substep_m`` / ``max_substep_rad``. A sub-step that would overlap an obstacle is cut
    short at the last free point (bisection to ~1 mm) and the remaining forward motion of the
    command is dropped; turning in place is always possible for a disc.

    With ``slide`` the blocked part of a sub-step moves along the obstacle instead, as
    Habitat's default ``allow_sliding`` does: the sub-step's displacement is tried along x
    only, then along y only (the worlds' walls are axis-aligned), and the command goes on.
    The sub-step still counts as a collision.
    """

    def __init__(
        self,
        world: World,
        pose: Sequence[float],
        radius: float = 0.25,
        max_substep_m: float = 0.05,
        max_substep_rad: float = 0.2,
        slide: bool = False,
    ):
        self.world = world
        self.slide = slide
        self.radius = float(radius)
        self.max_substep_m = max_substep_m
        self.max_substep_rad = max_substep_rad
        x, y, yaw = (float(v) for v in pose)
        if not world.disc_free(x, y, self.radius):
            raise ValueError(f"pose ({x:.2f}, {y:.2f}) is not free for a robot of radius {self.radius} m")
        self.x, self.y, self.yaw = x, y, wrap_angle(yaw)

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)

    def bumper(self, sectors: int = 3, reach_m: float = 0.01) -> float | None:
        """What a front bumper of ``sectors`` equal sectors over the front half reports: the
        centre bearing (rad, robot frame, left positive) of the sector touching an obstacle
        within ``reach_m`` of the robot's edge, or None. The bearing of the contact is the
        direction in which the distance to the nearest obstacle falls fastest (the clearance
        field's gradient); a contact behind the front half reads as its nearest front sector.
        """
        if sectors < 1:
            raise ValueError(f"a bumper needs ≥ 1 sector. Got {sectors}")
        clearance = self.world.clearance(self.x, self.y)
        if clearance >= self.radius + reach_m:
            return None
        h = 0.01
        gx = self.world.clearance(self.x + h, self.y) - self.world.clearance(self.x - h, self.y)
        gy = self.world.clearance(self.x, self.y + h) - self.world.clearance(self.x, self.y - h)
        if gx == 0.0 and gy == 0.0:
            return 0.0
        bearing = wrap_angle(math.atan2(-gy, -gx) - self.yaw)
        width = math.pi / sectors
        bearing = max(-math.pi / 2 + width / 2, min(math.pi / 2 - width / 2, bearing))
        return -math.pi / 2 + width * (math.floor((bearing + math.pi / 2) / width) + 0.5)

    def step(self, v: float, omega: float, dt: float) -> StepResult:
        n = max(1, int(math.ceil(max(abs(v) * dt / self.max_substep_m, abs(omega) * dt / self.max_substep_rad))))
        h = dt / n
        travelled = 0.0
        collided = False
        for _ in range(n):
            x, y, yaw = self.x, self.y, self.yaw
            nx, ny, nyaw = _arc(x, y, yaw, v, omega, h)
            if v != 0.0 and not self.world.disc_free(nx, ny, self.radius):
                lo, hi = 0.0, 1.0
                while (hi - lo) * abs(v) * h > 1e-3:
                    mid = (lo + hi) / 2
                    mx, my, _ = _arc(x, y, yaw, v, omega, h * mid)
                    if self.world.disc_free(mx, my, self.radius):
                        lo = mid
                    else:
                        hi = mid
                fx, fy, _ = _arc(x, y, yaw, v, omega, h * lo)
                collided = True
                if self.slide:
                    rx, ry = nx - fx, ny - fy  # the blocked rest of the sub-step
                    nx, ny = fx, fy
                    for sx, sy in sorted(((rx, 0.0), (0.0, ry)), key=lambda d: -abs(d[0] + d[1])):
                        if self.world.disc_free(fx + sx, fy + sy, self.radius):
                            nx, ny = fx + sx, fy + sy
                            break
                else:
                    nx, ny = fx, fy
                    v = 0.0
            travelled += math.hypot(nx - x, ny - y)
            self.x, self.y, self.yaw = nx, ny, wrap_angle(nyaw)
        return StepResult(collided, travelled)


def _arc(x: float, y: float, yaw: float, v: float, omega: float, t: float) -> tuple[float, float, float]:
    """Pose after driving (v, ω) for t seconds from (x, y, yaw), along the exact arc."""
    if abs(omega) < 1e-9:
        return x + v * t * math.cos(yaw), y + v * t * math.sin(yaw), yaw
    new_yaw = yaw + omega * t
    r = v / omega
    return x + r * (math.sin(new_yaw) - math.sin(yaw)), y - r * (math.cos(new_yaw) - math.cos(yaw)), new_yaw
