"""Path shape: waypoints become straight legs joined by clothoid-arc-clothoid fillets.

A piece is a stretch of path with curvature kappa(u) = k0 + c u for local arc
length u in [0, length] [m]: a line (k0 = c = 0), an arc (c = 0) or a clothoid.
Every corner is rounded by a symmetric fillet (half of the heading change in the
two clothoids, half in the arc), so heading and curvature are continuous; where
two corners compete for a short leg both fillets shrink in proportion. Pieces
are rows (s0, L, x0, y0, th0, k0, c). Positions on clothoids come from 10-point
Gauss-Legendre quadrature of (cos, sin) of the heading.

Input rules live here too: points must be finite, near-duplicates (closer than
``MERGE_DISTANCE_M``) merge, and a corner sharper than ``MAX_DEFLECTION_RAD`` is
rejected. ``neurotrack.waypoints`` builds the timed path from these pieces.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from neurotrack.geometry import wrap_angle

MERGE_DISTANCE_M = 1e-3
MAX_DEFLECTION_RAD = math.radians(170.0)
_COLLINEAR_RAD = 1e-9
_CLOTHOID_SHARE = 0.5  # fraction of each corner's heading change taken by its clothoids
_GL_X, _GL_W = np.polynomial.legendre.leggauss(10)
_GL_XL: list[float] = _GL_X.tolist()
_GL_WL: list[float] = _GL_W.tolist()

FloatArray = NDArray[np.float64]
Points = Sequence[Sequence[float]] | NDArray[np.floating[Any]]


# ---------------------------------------------------------------- pieces ---
# A piece has curvature kappa(u) = k0 + c u for u in [0, length], so its heading is
# th0 + k0 u + c u^2 / 2: a line (k0 = c = 0), an arc (c = 0) or a clothoid.


def piece_point(
    x0: float, y0: float, th0: float, k0: float, c: float, u: float
) -> tuple[float, float]:
    """Position at local arc length ``u`` [m] along one piece (scalar, no arrays)."""
    if c == 0.0:
        half = 0.5 * k0 * u
        chord = u if abs(half) < 1e-9 else math.sin(half) / half * u
        return x0 + chord * math.cos(th0 + half), y0 + chord * math.sin(th0 + half)
    half_u = 0.5 * u
    sx = sy = 0.0
    for node, weight in zip(_GL_XL, _GL_WL, strict=True):
        v = half_u * (1.0 + node)
        theta = th0 + k0 * v + 0.5 * c * v * v
        sx += weight * math.cos(theta)
        sy += weight * math.sin(theta)
    return x0 + half_u * sx, y0 + half_u * sy


def corner_pieces(deflection_rad: float) -> list[tuple[float, float, float]]:
    """Pieces (k0, c, length) of a unit-radius fillet turning by ``deflection_rad``
    (left if positive): clothoid in, arc, clothoid out."""
    mag = abs(deflection_rad)
    sign = 1.0 if deflection_rad > 0 else -1.0
    clothoid = _CLOTHOID_SHARE * mag  # length; heading change length / 2 on each
    arc = (1.0 - _CLOTHOID_SHARE) * mag
    return [
        (0.0, sign / clothoid, clothoid),
        (sign, 0.0, arc),
        (sign, -sign / clothoid, clothoid),
    ]


def corner_tangent(deflection_rad: float) -> float:
    """Distance [m] from the corner vertex to where a unit-radius fillet starts."""
    x, y, th = 0.0, 0.0, 0.0
    for k0, c, length in corner_pieces(abs(deflection_rad)):
        x, y = piece_point(x, y, th, k0, c, length)
        th += k0 * length + 0.5 * c * length * length
    mag = abs(deflection_rad)
    return x - y * math.cos(mag) / math.sin(mag)


# ---------------------------------------------------------------- input ----


def clean_points(points_xy: Points) -> tuple[FloatArray, list[int]]:
    """Validate, merge near-duplicates; returns the vertices and input -> vertex map."""
    try:
        raw = np.asarray(points_xy, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"waypoints must be a list of [x, y] pairs of numbers: {exc}") from exc
    if raw.ndim != 2 or raw.shape[1] != 2:
        raise ValueError(f"waypoints must be a list of [x, y] pairs, got shape {raw.shape}")
    bad = np.flatnonzero(~np.isfinite(raw).all(axis=1))
    if bad.size:
        raise ValueError(f"waypoint {int(bad[0])} is not finite: {raw[bad[0]].tolist()}")
    kept = [raw[0]] if len(raw) else []
    index_map: list[int] = [0] if len(raw) else []
    for point in raw[1:]:
        if math.hypot(*(point - kept[-1])) >= MERGE_DISTANCE_M:
            kept.append(point)
        index_map.append(len(kept) - 1)
    if len(kept) < 2:
        raise ValueError(
            f"a waypoint path needs at least 2 distinct points (closer than "
            f"{MERGE_DISTANCE_M} m are merged), got {len(kept)} from {len(raw)} input points"
        )
    # Near-duplicates keep the first point, except at the end: the path ends exactly
    # at the last waypoint, not up to 1 mm short of it (a no-op if it was not merged).
    if math.hypot(*(raw[-1] - kept[-2])) >= MERGE_DISTANCE_M:
        kept[-1] = raw[-1]
    return np.array(kept), index_map


_REJOIN_BACK_RAD = math.radians(60.0)  # a rejoining start's turn back onto the leg, at most


def start_vertices(
    vertices: FloatArray, heading_rad: float, radius_m: float, rejoin: bool = False
) -> tuple[FloatArray, int]:
    """Prepend virtual vertices so the path leaves the first point at ``heading_rad``.

    Returns the vertices and how many virtual ones were inserted after the first.
    A start heading within 100 deg of the first leg gets one virtual corner
    ahead of the start; a larger one gets two (a 90 deg turn, then the rest).

    ``rejoin``: a start within 100 deg of the first leg turns past it and back, so
    the path is *on* the leg (the line from the first point to the second) from a
    second virtual corner on it onwards, instead of cutting diagonally to the second
    point: an S of two fillets of ``radius_m`` (for a 90 deg start, 150 deg one way
    and 60 deg back, the excursion from the leg about ``radius_m``). The triangle
    start - corner 1 - corner 2 is the smallest whose sides hold both fillets. If the
    leg is too short for it, the start is the plain one.
    """
    p0, p1 = vertices[0], vertices[1]
    leg = p1 - p0
    deflection = wrap_angle(math.atan2(leg[1], leg[0]) - heading_rad)
    if abs(deflection) < _COLLINEAR_RAD:
        return vertices, 0
    ahead = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    if rejoin and abs(deflection) <= math.radians(100.0):
        off = abs(deflection)
        back = min(off, _REJOIN_BACK_RAD)
        out = off + back  # the first corner turns past the leg's direction by ``back``
        t1, t2 = radius_m * corner_tangent(out), radius_m * corner_tangent(back)
        # Sides by the law of sines: |p0 V1| = k sin(back), |V1 V2| = k sin(off),
        # |p0 V2| = k sin(out); each must hold its fillets' tangents.
        k = max(t1 / math.sin(back), (t1 + t2) / math.sin(off))
        length = float(np.hypot(*leg))
        along = k * math.sin(out)
        if along + t2 <= 0.5 * length:
            v1 = p0 + k * math.sin(back) * ahead
            v2 = p0 + (along / length) * leg
            return np.vstack([p0, v1, v2, vertices[1:]]), 2
    if abs(deflection) <= math.radians(100.0):
        reach = min(radius_m * corner_tangent(deflection), 0.5 * float(np.hypot(*leg)))
        return np.vstack([p0, p0 + reach * ahead, vertices[1:]]), 1
    reach = 2.0 * radius_m * corner_tangent(0.5 * math.pi)
    side_heading = heading_rad + math.copysign(0.5 * math.pi, deflection)
    side = np.array([math.cos(side_heading), math.sin(side_heading)])
    v1 = p0 + reach * ahead
    return np.vstack([p0, v1, v1 + reach * side, vertices[1:]]), 2


def fit_corners(
    vertices: FloatArray, radius_m: float | FloatArray, name_of: list[str]
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Deflection [rad], fillet radius [m] and tangent length [m] at every vertex.

    ``radius_m``: one radius for every corner, or one per vertex (a start-up turn's
    own). The first and last vertex get zeros. ``name_of[i]`` names vertex i in errors.
    """
    legs = np.diff(vertices, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    headings = np.arctan2(legs[:, 1], legs[:, 0])
    n = len(vertices)
    deflection = np.zeros(n)
    unit_tangent = np.zeros(n)
    for i in range(1, n - 1):
        d = wrap_angle(float(headings[i] - headings[i - 1]))
        if abs(d) > MAX_DEFLECTION_RAD:
            raise ValueError(
                f"the path turns by {math.degrees(abs(d)):.1f} deg at {name_of[i]}, more than "
                f"{math.degrees(MAX_DEFLECTION_RAD):.0f} deg: it would reverse on itself; "
                "add a waypoint to one side"
            )
        if abs(d) >= _COLLINEAR_RAD:
            deflection[i] = d
            unit_tangent[i] = corner_tangent(d)
    want = radius_m * unit_tangent
    allowed = want.copy()
    for j in range(n - 1):  # leg j is shared by the corners at vertices j and j + 1
        total = want[j] + want[j + 1]
        if total > lengths[j]:
            scale = lengths[j] / total
            allowed[j] = min(allowed[j], want[j] * scale)
            allowed[j + 1] = min(allowed[j + 1], want[j + 1] * scale)
    radius = np.divide(allowed, unit_tangent, out=np.zeros(n), where=unit_tangent > 0)
    return deflection, radius, allowed


def lay_pieces(
    vertices: FloatArray, deflection: FloatArray, radius: FloatArray, tangent: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Walk the legs and fillets; returns pieces (rows s0, L, x0, y0, th0, k0, c) and
    the arc length of each vertex's closest point (fillet midpoint) [m]."""
    legs = np.diff(vertices, axis=0)
    headings = np.arctan2(legs[:, 1], legs[:, 0])
    rows: list[tuple[float, ...]] = []
    vertex_s = np.zeros(len(vertices))
    x, y, s = float(vertices[0, 0]), float(vertices[0, 1]), 0.0

    def add(length: float, th0: float, k0: float, c: float) -> None:
        nonlocal x, y, s
        if length < 1e-12:
            return
        rows.append((s, length, x, y, th0, k0, c))
        x, y = piece_point(x, y, th0, k0, c, length)
        s += length

    for i in range(1, len(vertices)):
        th = float(headings[i - 1])
        ux, uy = math.cos(th), math.sin(th)
        end_x = vertices[i, 0] - tangent[i] * ux
        end_y = vertices[i, 1] - tangent[i] * uy
        add(max(0.0, (end_x - x) * ux + (end_y - y) * uy), th, 0.0, 0.0)
        vertex_s[i] = s
        if deflection[i] == 0.0 or radius[i] <= 0.0:
            continue
        r = float(radius[i])
        shape = corner_pieces(float(deflection[i]))
        start = s
        for k0, c, length in shape:
            add(length * r, th, k0 / r, c / (r * r))
            th += k0 * length + 0.5 * c * length * length
        vertex_s[i] = 0.5 * (start + s)
    vertex_s[-1] = s
    return np.array(rows), vertex_s



def clothoid_xy(
    x0: FloatArray, y0: FloatArray, th0: FloatArray, k0: FloatArray, c: FloatArray,
    u: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Clothoid positions by 10-point Gauss-Legendre, one row per point (vectorised)."""
    nodes = 0.5 * u[:, None] * (1.0 + _GL_X[None, :])
    theta = th0[:, None] + k0[:, None] * nodes + 0.5 * c[:, None] * nodes * nodes
    half_u = 0.5 * u
    return x0 + half_u * (np.cos(theta) @ _GL_W), y0 + half_u * (np.sin(theta) @ _GL_W)
