"""Corners that pass through their waypoint: a gentle swerve out, then the turn.

A fillet (``neurotrack.path_geometry``) whose heading turns one way only cannot
come near its vertex: with curvature at most 1/R it stays at least
R (1 / cos(d/2) - 1) from it at a deflection d (0.41 R at 90 deg; the
clothoid-arc-clothoid fillet 0.44 R). With R the vehicle's turning radius (a car
cannot turn tighter), the waypoint is missed by that much. To pass *through*
the waypoint the path must first swerve a little to the outside of the turn.

The pass-through corner replaces the vertex V by three vertices: A on the
incoming leg, D before V; V', pushed out from V along the corner's bisector by
``e``; B on the outgoing leg, D after V. V' gets the ordinary fillet of radius R
(turning by d + 2 g, where g is the swerve angle), and ``e`` is exactly the
distance from V' to that fillet's midpoint less ``PASS_INSIDE_M``, so the
midpoint lies that little inside V. A and B
get fillets of the *gentle* radius R2 (turning g the other way): the
counter-steer, at yaw rate v / R2. Every fillet is clothoid-arc-clothoid, so
heading and curvature stay continuous. D is the shortest distance for which the
fillets at A and V' fit between A and V' without overlapping (found by
bisection; ``e`` and g are a fixed point of D).

A corner gets the pass-through shape only if it turns by at most
``PASS_MAX_DEFLECTION_RAD`` and both its legs have room for it (with the
neighbouring corners' own needs). A leg too short for the gentle radius asked for
(a 10 m leg at 0.8 m/s and 0.04 rad/s: R2 = 20 m needs about 6 m of each leg) gets
one ``SHORT_LEG_SWERVE_FACTOR`` times tighter, a counter-steer at up to that many
times the rate asked: a waypoint passed with a small counter-steer rather than
missed by 0.44 R (0.57 m at the car's 1.3 m). Otherwise the corner keeps the plain
fillet, which :func:`neurotrack.path_geometry.fit_corners` shrinks on short legs as
always.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

from neurotrack.geometry import wrap_angle
from neurotrack.path_geometry import (
    MAX_DEFLECTION_RAD,
    FloatArray,
    corner_pieces,
    corner_tangent,
    piece_point,
)

PASS_MAX_DEFLECTION_RAD = math.radians(120.0)
#: The turn's midpoint is aimed this far inside the waypoint [m]: on ArduPilot's SITL
#: both models run 0.02-0.07 m outside their path at a corner's apex (the tracker's
#: error in a steady turn; docs/ARDUPILOT.md, "Corners"), and the swerve shrinks by as
#: much. Well within the 0.05 m the path is asked to pass its waypoints by.
PASS_INSIDE_M = 0.03
#: A corner whose legs are too short for the gentle radius asked for may use one this
#: many times tighter (its counter-steer at this many times the swerve rate).
SHORT_LEG_SWERVE_FACTOR = 2.0
_COLLINEAR_RAD = 1e-9
_TABLE = np.linspace(0.0, MAX_DEFLECTION_RAD, 681)  # 0.25 deg steps


def _apex(deflection_rad: float) -> float:
    """Distance [m] from the vertex to the midpoint of a unit-radius fillet."""
    if deflection_rad < _COLLINEAR_RAD:
        return 0.0
    pieces = corner_pieces(deflection_rad)
    x, y, th = 0.0, 0.0, 0.0
    (k0, c, clothoid), (k_arc, _, arc) = pieces[0], pieces[1]
    x, y = piece_point(x, y, th, k0, c, clothoid)
    th += 0.5 * c * clothoid * clothoid
    x, y = piece_point(x, y, th, k_arc, 0.0, 0.5 * arc)
    return math.hypot(x - corner_tangent(deflection_rad), y)


def _tangent(deflection_rad: float) -> float:
    return 0.0 if deflection_rad < _COLLINEAR_RAD else corner_tangent(deflection_rad)


_APEX: list[float] = [_apex(float(d)) for d in _TABLE]
_TANGENT: list[float] = [_tangent(float(d)) for d in _TABLE]
_STEP = float(_TABLE[1])


def _lookup(table: list[float], deflection_rad: float) -> float:
    """Linear interpolation in a table over ``_TABLE`` (clamped; scalar, no numpy)."""
    x = min(abs(deflection_rad), MAX_DEFLECTION_RAD) / _STEP
    i = min(int(x), len(table) - 2)
    return table[i] + (x - i) * (table[i + 1] - table[i])


def unit_apex(deflection_rad: float) -> float:
    """How far a unit-radius fillet passes from its vertex [m] (at |deflection|)."""
    return _lookup(_APEX, deflection_rad)


def unit_tangent(deflection_rad: float) -> float:
    """Vertex to where a unit-radius fillet starts [m] (``corner_tangent``, tabled)."""
    return _lookup(_TANGENT, deflection_rad)


def _swerve(mag: float, dist: float, radius: float) -> tuple[float, float]:
    """(e, g): V' offset [m] and swerve angle [rad] for A at ``dist`` before V."""
    along, lateral = math.sin(0.5 * mag), math.cos(0.5 * mag)
    e = max(radius * unit_apex(mag) - PASS_INSIDE_M, 0.0)
    g = 0.0
    for _ in range(8):  # contraction: e changes little with g
        g = math.atan2(e * lateral, dist + e * along)
        e = max(radius * unit_apex(mag + 2.0 * g) - PASS_INSIDE_M, 0.0)
    return e, g


@functools.lru_cache(maxsize=1024)  # a mission's corners often repeat (a survey's turns)
def pass_through_plan(mag: float, radius: float, gentle_radius: float,
                      room: float) -> tuple[float, float, float] | None:
    """(D, e, g) of a pass-through corner turning by ``mag`` [rad], A no further than
    ``room`` [m] from V along a leg with its gentle fillet; None if it does not fit."""
    if not (_COLLINEAR_RAD <= mag <= PASS_MAX_DEFLECTION_RAD):
        return None
    along, lateral = math.sin(0.5 * mag), math.cos(0.5 * mag)

    def slack(dist: float) -> tuple[float, float, float]:
        e, g = _swerve(mag, dist, radius)
        span = math.hypot(dist + e * along, e * lateral)
        need = gentle_radius * unit_tangent(g) + radius * unit_tangent(mag + 2.0 * g)
        return span - need, e, g

    lo, hi = 0.0, room
    if slack(hi)[0] < 0.0:  # even with A as far out as it may go, the fillets overlap
        return None
    for _ in range(20):  # to room / 1e6
        mid = 0.5 * (lo + hi)
        if slack(mid)[0] >= 0.0:
            hi = mid
        else:
            lo = mid
    _, e, g = slack(hi)
    if hi + gentle_radius * unit_tangent(g) > room:
        return None
    return hi, e, g


def pass_through_corners(
    vertices: FloatArray, names: list[str], candidates: Sequence[int], radius_m: float,
    gentle_radius_m: float,
) -> tuple[FloatArray, list[str], list[int], FloatArray]:
    """Replace each candidate vertex that has room by A, V', B (module docstring).

    Returns the new vertices, their names, the new index of every old vertex (V'
    for a replaced one) and the fillet radius of every new vertex.
    """
    n = len(vertices)
    legs = np.diff(vertices, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    headings = np.arctan2(legs[:, 1], legs[:, 0])
    deflection = np.zeros(n)
    for i in range(1, n - 1):
        deflection[i] = wrap_angle(float(headings[i] - headings[i - 1]))
    plain_use = radius_m * np.array([unit_tangent(float(d)) for d in deflection])
    plans: dict[int, tuple[float, float, float]] = {}
    gentle: dict[int, float] = {}  # the gentle radius each planned corner got
    for i in candidates:
        if not 1 <= i <= n - 2:
            continue
        # Each corner may use at most half of each of its legs.
        room = 0.5 * float(min(lengths[i - 1], lengths[i]))
        for r2 in (gentle_radius_m, gentle_radius_m / SHORT_LEG_SWERVE_FACTOR):
            plan = pass_through_plan(abs(float(deflection[i])), radius_m, r2, room)
            if plan is not None:
                plans[i], gentle[i] = plan, r2
                break

    def use(i: int) -> float:
        if i in plans:
            dist, _, g = plans[i]
            return dist + gentle[i] * unit_tangent(g)
        return float(plain_use[i]) if 1 <= i <= n - 2 else 0.0

    changed = True
    while changed:  # a leg too short for its two corners: they keep plain fillets
        changed = False
        for j in range(n - 1):
            if use(j) + use(j + 1) > lengths[j] and (j in plans or j + 1 in plans):
                plans.pop(j, None)
                plans.pop(j + 1, None)
                changed = True
    rows: list[FloatArray] = []
    new_names: list[str] = []
    radius: list[float] = []
    index: list[int] = []
    for i in range(n):
        if i not in plans:
            index.append(len(rows))
            rows.append(vertices[i])
            new_names.append(names[i])
            radius.append(radius_m)
            continue
        dist, e, _ = plans[i]
        u1 = legs[i - 1] / lengths[i - 1]
        u2 = legs[i] / lengths[i]
        out = u1 - u2
        out = out / math.hypot(out[0], out[1])
        v = vertices[i]
        rows.extend([v - dist * u1, v + e * out, v + dist * u2])
        new_names.extend([f"the swerve before {names[i]}", names[i],
                          f"the swerve after {names[i]}"])
        radius.extend([gentle[i], radius_m, gentle[i]])
        index.append(len(rows) - 2)
    return np.array(rows), new_names, index, np.array(radius)
