"""Path shape: waypoints become straight legs joined by clothoid-arc-clothoid fillets.

A piece is a stretch of path with curvature kappa(u) = k0 + c u for local arc
length u in [0, length] [m]: a line (k0 = c = 0), an arc (c = 0) or a clothoid.
Every corner is rounded by a fillet (half of the heading change in the two
clothoids, half in the arc), so heading and curvature are continuous; where two
corners compete for a short leg both fillets shrink in proportion. A turn that
leaves a point of rest (the start-up turn's first corner, the turn after a stop)
enters its arc along a short clothoid (``REST_ENTRY_SHARE``): yaw rate is speed
times curvature, so at the low speed there a quick rise of curvature is a gentle
rise of yaw rate, and the turn stays much nearer its point of rest. Pieces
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
CLOTHOID_SHARE = 0.5  # fraction of each corner's heading change taken by its clothoids
#: The entry clothoid's share for a turn from rest (see the module docstring). On the
#: car's 90-degree start at 1 m it cuts the start's squared distance from the first leg
#: (integrated over time) from 9.3 to 3.0 m^2 s, its largest yaw acceleration
#: unchanged at 1.6 rad/s^2 (docs/ARDUPILOT.md, "The start").
REST_ENTRY_SHARE = 0.1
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


def corner_pieces(deflection_rad: float, entry_share: float = CLOTHOID_SHARE
                  ) -> list[tuple[float, float, float]]:
    """Pieces (k0, c, length) of a unit-radius fillet turning by ``deflection_rad``
    (left if positive): clothoid in, arc, clothoid out. ``entry_share``: the entry
    clothoid's length over the deflection (the exit's is ``CLOTHOID_SHARE``; each
    clothoid turns by half its length, the arc by the rest)."""
    mag = abs(deflection_rad)
    sign = 1.0 if deflection_rad > 0 else -1.0
    entry, exit_ = entry_share * mag, CLOTHOID_SHARE * mag
    arc = mag - 0.5 * (entry + exit_)
    return [
        (0.0, sign / entry, entry),
        (sign, 0.0, arc),
        (sign, -sign / exit_, exit_),
    ]


def corner_tangents(deflection_rad: float, entry_share: float = CLOTHOID_SHARE
                    ) -> tuple[float, float]:
    """Distances [m] from the corner vertex to where a unit-radius fillet starts (on
    the incoming leg) and ends (on the outgoing one); equal for a symmetric fillet."""
    x, y, th = 0.0, 0.0, 0.0
    for k0, c, length in corner_pieces(abs(deflection_rad), entry_share):
        x, y = piece_point(x, y, th, k0, c, length)
        th += k0 * length + 0.5 * c * length * length
    mag = abs(deflection_rad)
    return x - y * math.cos(mag) / math.sin(mag), y / math.sin(mag)


def corner_tangent(deflection_rad: float) -> float:
    """Distance [m] from the corner vertex to where a symmetric unit-radius fillet
    starts (and ends)."""
    return corner_tangents(deflection_rad)[0]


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


#: A rejoining start's turn back onto the leg, at most. 45 deg keeps the S nearest the
#: leg with the short entry of a turn from rest (60 deg: 2.8 times the squared distance
#: over time on a 90-degree start; 30 deg: 1.5x the yaw acceleration).
_REJOIN_BACK_RAD = math.radians(45.0)
#: A start further than this off its first leg has the leg behind it: the forward
#: start loops round (``_start_behind``), a car backs up first (``neurotrack.reverse_start``).
START_BEHIND_RAD = math.radians(100.0)
#: A plain start whose corner ends this near the first leg's line needs no S: on
#: ArduPilot's skid (0.1 m start turn) the S's turn back was a yaw-rate reversal for
#: 0.01 m less cross-track RMS on the square started 90 deg off.
PLAIN_START_OFFSET_M = 0.2
#: A first fillet that begins at most this many radii from the start (after a short
#: straight) is still a turn from rest: at 0.5 m/s^2 from rest the path is at ~0.5 m/s
#: there, and the short entry asks at most ~1.5 rad/s^2 of yaw acceleration at 0.7 m.
REST_STRAIGHT_RADII = 0.25


def start_vertices(
    vertices: FloatArray, heading_rad: float, radius_m: float, rejoin: bool = False
) -> tuple[FloatArray, int, bool]:
    """Prepend virtual vertices so the path leaves the first point at ``heading_rad``.

    Returns the vertices, how many virtual ones were inserted after the first, and
    whether the first of them is a turn from rest (below).
    A start heading within 100 deg of the first leg gets one virtual corner
    ahead of the start; a larger one gets two (a 90 deg turn, then the rest). Where
    the first virtual corner's fillet begins at the start point itself, or within
    ``REST_STRAIGHT_RADII`` of it, it is a turn from rest: it enters along the short
    clothoid of ``REST_ENTRY_SHARE`` (``fit_corners``' ``entry_share``). A shallower
    rejoining start runs straight further first, and its corner is an ordinary one.

    ``rejoin``: a start within 100 deg of the first leg turns past it and back, so
    the path is *on* the leg (the line from the first point to the second) from a
    second virtual corner on it onwards, instead of cutting diagonally to the second
    point: an S of two fillets of ``radius_m`` (for a 90 deg start, 135 deg one way
    and 45 deg back, the excursion from the leg about 1.1 ``radius_m``). The triangle
    start - corner 1 - corner 2 is the smallest whose sides hold both fillets. If the
    leg is too short for it, or the plain start's corner ends within
    ``PLAIN_START_OFFSET_M`` of the leg's line (a turn nearly in place: a skid's), the
    start is the plain one: its diagonal to the first waypoint is as near the leg, and
    it turns one way only. A start more than 100 deg off (the first leg behind) loops
    forward the same way: two corners of half its turn past the leg each, then one
    back onto the leg (``_rejoin_around``), instead of two 90 deg corners and a
    diagonal to the first waypoint.
    """
    p0, p1 = vertices[0], vertices[1]
    leg = p1 - p0
    deflection = wrap_angle(math.atan2(leg[1], leg[0]) - heading_rad)
    if abs(deflection) < _COLLINEAR_RAD:
        return vertices, 0, False
    ahead = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    if abs(deflection) > START_BEHIND_RAD:
        return _start_behind(vertices, ahead, heading_rad, deflection, radius_m, rejoin)
    entry = radius_m * corner_tangents(deflection, REST_ENTRY_SHARE)[0]
    if rejoin and entry * math.sin(abs(deflection)) > PLAIN_START_OFFSET_M:
        off = abs(deflection)
        back = min(off, _REJOIN_BACK_RAD)
        out = off + back  # the first corner turns past the leg's direction by ``back``
        t2 = radius_m * corner_tangent(back)
        for share in (REST_ENTRY_SHARE, CLOTHOID_SHARE):
            t1_in, t1_out = (radius_m * t for t in corner_tangents(out, share))
            # Sides by the law of sines: |p0 V1| = k sin(back), |V1 V2| = k sin(off),
            # |p0 V2| = k sin(out); each must hold its fillets' tangents.
            k = max(t1_in / math.sin(back), (t1_out + t2) / math.sin(off))
            if k * math.sin(back) - t1_in <= REST_STRAIGHT_RADII * radius_m:
                break  # the first fillet begins at rest, or nearly: a turn from rest
        # else: a long straight first (a shallow start): the turn is not from rest
        length = float(np.hypot(*leg))
        along = k * math.sin(out)
        if along + t2 <= 0.5 * length:
            v1 = p0 + k * math.sin(back) * ahead
            v2 = p0 + (along / length) * leg
            return np.vstack([p0, v1, v2, vertices[1:]]), 2, share == REST_ENTRY_SHARE
    reach = min(entry, 0.5 * float(np.hypot(*leg)))
    return np.vstack([p0, p0 + reach * ahead, vertices[1:]]), 1, True


def _start_behind(vertices: FloatArray, ahead: FloatArray, heading_rad: float,
                  deflection: float, radius_m: float, rejoin: bool
                  ) -> tuple[FloatArray, int, bool]:
    """``start_vertices`` more than 100 deg off the first leg: a 90 deg turn from rest,
    then the rest, or (``rejoin``, if that plain start strays from the leg's line)
    ``_rejoin_around``'s loop."""
    p0, leg = vertices[0], vertices[1] - vertices[0]
    t1_in, t1_out = (radius_m * t for t in corner_tangents(0.5 * math.pi, REST_ENTRY_SHARE))
    side_heading = heading_rad + math.copysign(0.5 * math.pi, deflection)
    side = np.array([math.cos(side_heading), math.sin(side_heading)])
    v1 = p0 + t1_in * ahead
    v2 = v1 + (t1_out + radius_m * corner_tangent(0.5 * math.pi)) * side
    if rejoin and abs(_lateral(v2 - p0, leg)) > PLAIN_START_OFFSET_M:
        around = _rejoin_around(vertices, heading_rad, deflection, radius_m)
        if around is not None:
            return around
    return np.vstack([p0, v1, v2, vertices[1:]]), 2, True


def _lateral(offset: FloatArray, leg: FloatArray) -> float:
    """Signed distance of ``offset`` from the line along ``leg`` (left positive) [m]."""
    return float((leg[0] * offset[1] - leg[1] * offset[0]) / np.hypot(*leg))


def _rejoin_around(vertices: FloatArray, heading_rad: float, deflection: float,
                   radius_m: float) -> tuple[FloatArray, int, bool] | None:
    """A start more than 100 deg off the first leg that turns past it and back onto it
    (``start_vertices``' rejoin): two corners of half the turn past the leg each, the
    first a turn from rest, then one back by ``_REJOIN_BACK_RAD`` onto the leg's line.
    None if the leg has no room for it."""
    p0, p1 = vertices[0], vertices[1]
    leg = p1 - p0
    sign = math.copysign(1.0, deflection)
    back = _REJOIN_BACK_RAD
    half = 0.5 * (abs(deflection) + back)
    t1_in, t1_out = (radius_m * t for t in corner_tangents(half, REST_ENTRY_SHARE))
    t_mid, t_back = radius_m * corner_tangent(half), radius_m * corner_tangent(back)
    h1, h2 = heading_rad + sign * half, heading_rad + sign * 2.0 * half

    def unit(h: float) -> FloatArray:
        return np.array([math.cos(h), math.sin(h)])

    ahead = unit(heading_rad)
    a, b = t1_in, t1_out + t_mid  # the shortest sides that hold the fillets
    lateral = _lateral(a * ahead + b * unit(h1), leg)
    approach = _lateral(unit(h2), leg)  # lateral speed of the last side, per metre
    if lateral * approach >= 0.0:
        return None  # the last side would not come back to the leg
    c = -lateral / approach
    if c < t_mid + t_back:  # too short for its fillets: all three sides longer
        scale = (t_mid + t_back) / c
        a, b, c = a * scale, b * scale, c * scale
    v1 = p0 + a * ahead
    v2 = v1 + b * unit(h1)
    v3 = v2 + c * unit(h2)
    length = float(np.hypot(*leg))
    along = float(np.dot(v3 - p0, leg)) / length
    if along + t_back > 0.5 * length:
        return None
    return (np.vstack([p0, v1, v2, v3, vertices[1:]]), 3,
            a - t1_in <= REST_STRAIGHT_RADII * radius_m)


def _entry_shares(n: int, entry_share: FloatArray | None) -> FloatArray:
    """Every vertex's entry clothoid share: as given, or the symmetric fillet's."""
    return np.full(n, CLOTHOID_SHARE) if entry_share is None else entry_share


def fit_corners(
    vertices: FloatArray, radius_m: float | FloatArray, name_of: list[str],
    entry_share: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Deflection [rad], fillet radius [m] and entry tangent length [m] at every vertex.

    ``radius_m``: one radius for every corner, or one per vertex (a start-up turn's
    own). ``entry_share``: one per vertex (``corner_pieces``); None = symmetric
    fillets. The first and last vertex get zeros. ``name_of[i]`` names vertex i in
    errors.
    """
    legs = np.diff(vertices, axis=0)
    lengths = np.hypot(legs[:, 0], legs[:, 1])
    headings = np.arctan2(legs[:, 1], legs[:, 0])
    n = len(vertices)
    share = _entry_shares(n, entry_share)
    deflection = np.zeros(n)
    unit_in, unit_out = np.zeros(n), np.zeros(n)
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
            unit_in[i], unit_out[i] = corner_tangents(d, float(share[i]))
    want = np.where(unit_in > 0.0, np.broadcast_to(radius_m, (n,)), 0.0)
    radius = want.copy()
    for j in range(n - 1):  # leg j is shared by the corners at vertices j and j + 1
        total = want[j] * unit_out[j] + want[j + 1] * unit_in[j + 1]
        if total > lengths[j]:
            scale = lengths[j] / total
            radius[j] = min(radius[j], want[j] * scale)
            radius[j + 1] = min(radius[j + 1], want[j + 1] * scale)
    return deflection, radius, radius * unit_in


def lay_pieces(
    vertices: FloatArray, deflection: FloatArray, radius: FloatArray, tangent: FloatArray,
    entry_share: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Walk the legs and fillets; returns pieces (rows s0, L, x0, y0, th0, k0, c) and
    the arc length of each vertex's closest point (fillet midpoint) [m]. ``tangent``
    and ``entry_share`` as from and to :func:`fit_corners`."""
    legs = np.diff(vertices, axis=0)
    headings = np.arctan2(legs[:, 1], legs[:, 0])
    share = _entry_shares(len(vertices), entry_share)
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
        shape = corner_pieces(float(deflection[i]), float(share[i]))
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
