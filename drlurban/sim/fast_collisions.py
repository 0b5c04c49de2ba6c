"""Which pairs of vehicles highway-env's collision check can leave alone, decided quickly.

`Road.step` calls `handle_collisions` on every pair of vehicles. For almost all of them it
does nothing, for one of two reasons, both checked here without changing any outcome:

1. The spherical pre-check of `RoadObject._is_colliding` fails: the distance between centres
   exceeds `(diagonal_a + diagonal_b) / 2 + speed_a * dt`. `close_pairs` evaluates exactly
   that test for all pairs at once, with the same floating-point operations (the distance is
   `sqrt(ddot)`, as `np.linalg.norm` computes it; see `drlurban.sim.fast_lanes`).
2. `utils.are_polygons_intersecting` finds an edge normal along which the two rectangles,
   one of them swept by the relative displacement over `dt`, do not overlap; it then
   returns "not intersecting, will not intersect" and nothing happens. `clearly_apart` runs
   the same separating-axis test in plain floats and answers True only when the gap on
   some axis exceeds `SEPARATION_MARGIN`. highway-env's computation of the same gap (corners
   from a rotation matrix, normals from corner differences, `ndarray.dot` projections)
   differs from the exact value by rounding errors of order 1e-11 m for positions within
   1 km of the origin (1e-8 m within 10 km), so it finds that gap positive too.

Every other pair goes through highway-env's own `handle_collisions`, in highway-env's order.
"""

from __future__ import annotations

import math

import numpy as np
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import RoadObject

#: A gap along a separating axis [m] that the exact computation cannot see as an overlap.
SEPARATION_MARGIN = 1e-6


def close_pairs(positions: np.ndarray, diagonals: np.ndarray, speeds: np.ndarray, dt: float):
    """The pairs (i < j, in highway-env's loop order) that pass the spherical pre-check."""
    delta = positions[None, :, :] - positions[:, None, :]  # other.position - self.position
    distance = np.sqrt(np.vecdot(delta, delta))
    reach = (diagonals[:, None] + diagonals[None, :]) / 2 + (speeds * dt)[:, None]
    rows, cols = np.nonzero(np.triu(~(distance > reach), 1))
    return zip(rows.tolist(), cols.tolist())


def is_plain_rectangle(obj) -> bool:
    """Whether `obj` collides as highway-env's RoadObject does (rectangle, velocity, checks)."""
    cls = type(obj)
    return (
        isinstance(obj, Vehicle)
        and cls.handle_collisions is RoadObject.handle_collisions
        and cls._is_colliding is RoadObject._is_colliding
        and cls.polygon is RoadObject.polygon
        and cls.velocity is Vehicle.velocity
    )


def clearly_apart(a, b, dt: float) -> bool:
    """Whether `are_polygons_intersecting(a.polygon(), b.polygon(), a.velocity * dt,
    b.velocity * dt)` surely finds a separating axis (see the module's docstring)."""
    ca, sa = math.cos(a.heading), math.sin(a.heading)
    cb, sb = math.cos(b.heading), math.sin(b.heading)
    ax, ay = a.position.tolist()
    bx, by = b.position.tolist()
    # Relative displacement over dt, by which a's projection is swept.
    dx = (a.speed * ca - b.speed * cb) * dt
    dy = (a.speed * sa - b.speed * sb) * dt
    half_la, half_wa = a.LENGTH / 2, a.WIDTH / 2
    half_lb, half_wb = b.LENGTH / 2, b.WIDTH / 2
    # The edge normals of the two rectangles: their headings and the perpendiculars.
    for ux, uy in ((ca, sa), (-sa, ca), (cb, sb), (-sb, cb)):
        centre_a = ax * ux + ay * uy
        centre_b = bx * ux + by * uy
        radius_a = half_la * abs(ca * ux + sa * uy) + half_wa * abs(ca * uy - sa * ux)
        radius_b = half_lb * abs(cb * ux + sb * uy) + half_wb * abs(cb * uy - sb * ux)
        sweep = dx * ux + dy * uy
        min_a = centre_a - radius_a + min(sweep, 0.0)
        max_a = centre_a + radius_a + max(sweep, 0.0)
        if centre_b - radius_b - max_a > SEPARATION_MARGIN:
            return True
        if min_a - (centre_b + radius_b) > SEPARATION_MARGIN:
            return True
    return False
