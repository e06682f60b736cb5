"""Nearest-chord queries on a path's node polyline (projection onto the path).

A uniform grid of 2 m cells answers whole-path queries in about constant time
near the path (a point more than ~20 m from it falls back to checking every
chord); chords longer than a cell (the middles of long straights) are not in the
grid but checked on every whole-path query, so a 14 km straight costs one entry,
not 7000 cells; windowed queries around a hint scan blocks of chords, skipping those
whose bounding box cannot hold anything nearer.
"""

from __future__ import annotations

import math
from collections.abc import Generator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
_CHUNK = 4096  # rows converted per C call (each well under a millisecond)


@dataclass(frozen=True, slots=True)
class ChordArrays:
    """A :class:`ChordIndex` as arrays: chords (start, direction, squared length), the
    bounding boxes of blocks of chords, the long chords, the grid (keys, chords)."""

    ax: FloatArray
    ay: FloatArray
    bx: FloatArray
    by: FloatArray
    len2: FloatArray
    boxes: tuple[FloatArray, FloatArray, FloatArray, FloatArray]  # x_min, x_max, y_min, y_max
    long: NDArray[np.int64]
    keys: NDArray[np.int64]
    chords: NDArray[np.int64]

    @classmethod
    def of(cls, xs: FloatArray, ys: FloatArray) -> ChordArrays:
        """The arrays of the node polyline (xs, ys) [m]."""
        ax, ay = xs[:-1], ys[:-1]
        bx, by = xs[1:] - ax, ys[1:] - ay
        len2 = np.maximum(bx * bx + by * by, 1e-18)
        n, b = len(ax), ChordIndex._BLOCK
        pad = (-n) % b
        lo_x = np.concatenate([np.minimum(xs[:-1], xs[1:]), np.full(pad, np.inf)])
        hi_x = np.concatenate([np.maximum(xs[:-1], xs[1:]), np.full(pad, -np.inf)])
        lo_y = np.concatenate([np.minimum(ys[:-1], ys[1:]), np.full(pad, np.inf)])
        hi_y = np.concatenate([np.maximum(ys[:-1], ys[1:]), np.full(pad, -np.inf)])
        boxes = (lo_x.reshape(-1, b).min(axis=1), hi_x.reshape(-1, b).max(axis=1),
                 lo_y.reshape(-1, b).min(axis=1), hi_y.reshape(-1, b).max(axis=1))
        cell = ChordIndex._CELL_M
        ix0 = np.floor(np.minimum(xs[:-1], xs[1:]) / cell).astype(np.int64)
        ix1 = np.floor(np.maximum(xs[:-1], xs[1:]) / cell).astype(np.int64)
        iy0 = np.floor(np.minimum(ys[:-1], ys[1:]) / cell).astype(np.int64)
        iy1 = np.floor(np.maximum(ys[:-1], ys[1:]) / cell).astype(np.int64)
        short = len2 <= cell * cell
        chord = np.flatnonzero(short)
        ix0, ix1, iy0, iy1 = ix0[short], ix1[short], iy0[short], iy1[short]
        keys = np.concatenate([_key(ix, iy) for ix in (ix0, ix1) for iy in (iy0, iy1)])
        chords = np.tile(chord, 4)
        order = np.lexsort((chords, keys))
        keys, chords = keys[order], chords[order]
        fresh = np.concatenate([[True], (np.diff(keys) != 0) | (np.diff(chords) != 0)])
        return cls(ax, ay, bx, by, len2, boxes, np.flatnonzero(~short), keys[fresh],
                   chords[fresh])


def _key(ix: NDArray[np.int64], iy: NDArray[np.int64]) -> NDArray[np.int64]:
    return ix * ChordIndex._STRIDE + iy


class ChordIndex:
    """Nearest chord of the node polyline: a uniform grid of cells for whole-path queries.

    Each chord (node k to k + 1) up to a cell long is listed in the cells its
    bounding box touches (at most 2 x 2); a longer one (straight, so its nearest
    point is exact) is kept apart and checked on every whole-path query. A query
    searches square rings of cells outward until no unsearched cell can hold
    anything nearer; beyond ``_MAX_RINGS`` (a point far from the path) it falls
    back to checking every chord.
    """

    _CELL_M = 2.0
    _BLOCK = 8  # chords per bounding box for windowed queries
    _MAX_RINGS = 12
    _STRIDE = 1 << 31

    def __init__(self, xs: FloatArray, ys: FloatArray) -> None:
        for _ in self._fill(ChordArrays.of(xs, ys)):
            pass

    @classmethod
    def assemble(cls, arrays: ChordArrays) -> Generator[None, None, ChordIndex]:
        """The index of :meth:`arrays`, made in steps: one ``next`` per chunk of rows
        (each well under a millisecond), the index as the generator's return value."""
        index = cls.__new__(cls)
        yield from index._fill(arrays)
        return index

    def arrays(self) -> ChordArrays:
        """The index as arrays only (what :meth:`assemble` takes): cheap to pickle."""
        return ChordArrays(self.ax, self.ay, self.bx, self.by, self.len2, self._box_arrays,
                            self._long, self.keys, self.chords)

    def _fill(self, arrays: ChordArrays) -> Generator[None, None, None]:
        self.ax, self.ay, self.bx, self.by = arrays.ax, arrays.ay, arrays.bx, arrays.by
        self.len2, self._box_arrays = arrays.len2, arrays.boxes
        self._long, self.keys, self.chords = arrays.long, arrays.keys, arrays.chords
        # The same chords as plain floats for windowed (per-tick) queries, made in
        # chunks: one list(zip(...)) of 82 000 rows is a single C call holding the GIL
        # for ~58 ms (measured), which stalls the event loop while the daemon builds
        # a path in its worker thread; a 4096-row chunk holds it ~1 ms.
        self._rows: list[tuple[float, float, float, float, float]] = []
        for lo in range(0, len(self.ax), _CHUNK):
            part = slice(lo, lo + _CHUNK)
            self._rows.extend(zip(
                self.ax[part].tolist(), self.ay[part].tolist(), self.bx[part].tolist(),
                self.by[part].tolist(), self.len2[part].tolist(), strict=True))
            yield
        # Bounding boxes (x_min, x_max, y_min, y_max) of blocks of _BLOCK consecutive
        # chords: a windowed query skips every block that cannot hold a nearer chord.
        self._boxes: list[tuple[float, float, float, float]] = []
        lo_x, hi_x, lo_y, hi_y = self._box_arrays
        for lo in range(0, len(lo_x), _CHUNK):
            part = slice(lo, lo + _CHUNK)
            self._boxes.extend(zip(lo_x[part].tolist(), hi_x[part].tolist(),
                                   lo_y[part].tolist(), hi_y[part].tolist(), strict=True))
            yield

    def nearest(self, x: float, y: float, chords: NDArray[np.int64]) -> tuple[int, float]:
        """(chord index, parameter in [0, 1]) of the nearest among ``chords``."""
        k, u, _ = self._best(x, y, chords)
        return k, u

    def nearest_in(self, x: float, y: float, lo: int, hi: int, first: int) -> tuple[int, float]:
        """Nearest among chords ``lo .. hi - 1``: what :meth:`nearest` returns, cheaper.

        Plain floats, the same operations in the same order as the numpy version,
        ties going to the lowest index: the same result to the last bit. The block
        holding chord ``first`` (the hint) is searched first; any other block whose
        bounding box is (safely) further than the best distance so far is skipped,
        so a query near the path touches one or two blocks, not the whole window.
        """
        if not lo <= first < hi:
            raise ValueError(f"no chords in the window {lo}..{hi} around {first}")
        b = self._BLOCK
        best = (math.inf, hi, 0.0)  # (d2, chord, u)
        start = first // b
        best = self._scan(x, y, max(lo, start * b), min(hi, start * b + b), best)
        for block in range(lo // b, (hi - 1) // b + 1):
            if block == start:
                continue
            x0, x1, y0, y1 = self._boxes[block]
            gx = max(x0 - x, 0.0, x - x1)
            gy = max(y0 - y, 0.0, y - y1)
            if (gx * gx + gy * gy) * (1.0 - 1e-9) - 1e-15 > best[0]:
                continue  # every chord in it is strictly further (rounding included)
            best = self._scan(x, y, max(lo, block * b), min(hi, block * b + b), best)
        return best[1], best[2]

    def _scan(self, x: float, y: float, lo: int, hi: int,
              best: tuple[float, int, float]) -> tuple[float, int, float]:
        """Fold chords ``lo .. hi - 1`` into ``best`` = (d2, chord, u); lowest index wins ties."""
        best_d2, best_k, best_u = best
        rows = self._rows
        for k in range(lo, hi):
            ax, ay, bx, by, len2 = rows[k]
            u = min(max(((x - ax) * bx + (y - ay) * by) / len2, 0.0), 1.0)
            ex = ax + u * bx - x
            ey = ay + u * by - y
            d2 = ex * ex + ey * ey
            if d2 < best_d2 or (d2 == best_d2 and k < best_k):
                best_d2, best_k, best_u = d2, k, u
        return best_d2, best_k, best_u

    def nearest_anywhere(self, x: float, y: float) -> tuple[int, float]:
        """Nearest chord of the whole polyline."""
        cx, cy = math.floor(x / self._CELL_M), math.floor(y / self._CELL_M)
        best = self._best(x, y, self._long) if self._long.size else None
        for ring in range(self._MAX_RINGS):
            if best is not None and (ring - 1) * self._CELL_M > math.sqrt(best[2]):
                return best[0], best[1]
            candidates = self._ring(cx, cy, ring)
            if candidates.size:
                found = self._best(x, y, candidates)
                best = found if best is None or found[2] < best[2] else best
        k, u, _ = self._best(x, y, np.arange(len(self.ax)))
        return k, u

    def _ring(self, cx: int, cy: int, ring: int) -> NDArray[np.int64]:
        span = np.arange(-ring, ring + 1)
        if ring == 0:
            ix, iy = np.array([cx]), np.array([cy])
        else:
            side = np.full(span.size, ring)
            ix = cx + np.concatenate([span, span, -side, side])
            iy = cy + np.concatenate([-side, side, span, span])
        keys = _key(ix.astype(np.int64), iy.astype(np.int64))
        lo = np.searchsorted(self.keys, keys, side="left")
        hi = np.searchsorted(self.keys, keys, side="right")
        hits = [self.chords[a:b] for a, b in zip(lo.tolist(), hi.tolist(), strict=True) if b > a]
        return np.concatenate(hits) if hits else np.zeros(0, dtype=np.int64)

    def _best(self, x: float, y: float, chords: NDArray[np.int64]) -> tuple[int, float, float]:
        ax, ay, bx, by = self.ax[chords], self.ay[chords], self.bx[chords], self.by[chords]
        u = np.clip(((x - ax) * bx + (y - ay) * by) / self.len2[chords], 0.0, 1.0)
        d2 = (ax + u * bx - x) ** 2 + (ay + u * by - y) ** 2
        i = int(np.argmin(d2))
        return int(chords[i]), float(u[i]), float(d2[i])
