"""Geometric ground-truth coverage in simulation: the area of the cloth mesh's shadow on the bed top.

:func:`mesh_coverage` is the area of the union of the cloth's triangles
projected vertically onto the bed top, measured along scan lines a few
millimetres apart (exact along each line).  :func:`side_coverage` restricts it
to one long half of the bed, :func:`coverage_of_sides` gives both halves and
the whole from one pass, and :func:`coverage_grid` gives the covered cells as
an image.  The task itself measures coverage from an image
(:func:`bedtask.coverage.image_coverage`); this is the simulator's truth that
image coverage, the oracle and the dataset labels are checked against.
"""

from __future__ import annotations

import numpy as np

from bedtask.types import BedGeometry, Side


def _check_mesh(vertices, triangles) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices)
    t = np.asarray(triangles)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must be an (N, 3) array, got shape {v.shape}")
    if not np.issubdtype(v.dtype, np.number) or not np.all(np.isfinite(v)):
        raise ValueError("vertices must be finite numbers (found NaN, inf or non-numeric values)")
    if t.size == 0:
        return v.astype(float), np.zeros((0, 3), np.int64)
    if t.ndim != 2 or t.shape[1] != 3:
        raise ValueError(f"triangles must be an (M, 3) array of vertex indices, got shape {t.shape}")
    if not np.issubdtype(t.dtype, np.integer):
        raise ValueError(f"triangles must be an integer array of vertex indices, got dtype {t.dtype}")
    if t.min() < 0 or t.max() >= len(v):
        raise ValueError(
            f"triangles index vertices {t.min()}..{t.max()} but there are {len(v)} vertices"
        )
    return v.astype(float), t.astype(np.int64)


def _grid_shape(bed: BedGeometry, resolution: float) -> tuple[int, int]:
    if not (np.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a positive number of metres, got {resolution}")
    nx = max(1, int(round(bed.length / resolution)))
    ny = 2 * max(1, int(round(bed.width / resolution / 2)))  # even, so the two long halves split cleanly
    if nx * ny > 50_000_000:
        raise ValueError(f"resolution {resolution} m gives a {nx}x{ny} grid; use a coarser one")
    return nx, ny


#: Cloth lower than this below the bed-top plane does not cover it (m): it hangs down a side, or a coarse
#: triangle cuts through the mattress.  Cloth draped over the mattress's rounded edge (radius ~2 cm) counts.
BELOW_TOP_TOLERANCE = 0.025


def clip_above(vertices, triangles, z_min: float) -> tuple[np.ndarray, np.ndarray]:
    """The part of a triangle mesh at or above the plane ``z = z_min``, as a new triangle mesh.

    A triangle wholly above is kept, one wholly below dropped, and one that
    crosses the plane is cut along it (into one or two triangles).
    """
    v, t = _check_mesh(vertices, triangles)
    if len(t) == 0:
        return v, t
    above = v[t][:, :, 2] >= z_min
    n_above = above.sum(1)
    keep = t[n_above == 3]
    out_v = [v]
    out_t = [keep]
    base = len(v)
    cut = np.flatnonzero((n_above == 1) | (n_above == 2))
    new_pts, new_tris = [], []
    for k in cut:
        tri = t[k]
        ab = above[k]
        # rotate so that the odd vertex (alone on its side of the plane) comes first
        odd = int(np.flatnonzero(ab if n_above[k] == 1 else ~ab)[0])
        i0, i1, i2 = tri[odd], tri[(odd + 1) % 3], tri[(odd + 2) % 3]
        p0, p1, p2 = v[i0], v[i1], v[i2]

        def cross(a, b):
            s = (z_min - a[2]) / (b[2] - a[2])
            return a + s * (b - a)

        q1, q2 = cross(p0, p1), cross(p0, p2)
        j = base + len(new_pts)
        new_pts += [q1, q2]
        if n_above[k] == 1:  # only the odd vertex is above: one small triangle
            new_tris.append([i0, j, j + 1])
        else:  # the odd vertex is below: a quadrilateral, two triangles
            new_tris += [[j, i1, i2], [j, i2, j + 1]]
    if new_pts:
        out_v.append(np.asarray(new_pts))
        out_t.append(np.asarray(new_tris, np.int64))
    return np.concatenate(out_v), np.concatenate(out_t)


def _row_spans(vertices, triangles, bed: BedGeometry, ny: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The union of the triangles' vertical shadows along each of ``ny`` scan rows over the bed top.

    Row ``r`` is the line ``y = -W/2 + (r + 0.5) * W / ny``.  Each triangle is cut
    exactly by the rows it spans, the cuts are clipped to ``|x| <= L/2`` and merged
    per row.  Returns ``(row, x0, x1)``: disjoint covered intervals, sorted by row then x.
    """
    v, t = clip_above(vertices, triangles, bed.height - BELOW_TOP_TOLERANCE)
    empty = (np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
    if len(t) == 0:
        return empty
    hx, y0, dy = bed.length / 2, -bed.width / 2, bed.width / ny
    # each triangle's vertices sorted by y: a (lowest), b, c (highest)
    tri_v = v[t][:, :, :2]
    tri_v = np.take_along_axis(tri_v, np.argsort(tri_v[:, :, 1], axis=1)[:, :, None], axis=1)
    (xa, ya), (xb, yb), (xc, yc) = tri_v[:, 0].T, tri_v[:, 1].T, tri_v[:, 2].T
    r0 = np.maximum(np.ceil((ya - y0) / dy - 0.5), 0)
    r1 = np.minimum(np.floor((yc - y0) / dy - 0.5), ny - 1)
    xs = tri_v[:, :, 0]
    keep = (r1 >= r0) & (yc > ya) & (xs.max(1) >= -hx) & (xs.min(1) <= hx)
    if not np.any(keep):
        return empty
    xa, ya, xb, yb, xc, yc = (a[keep] for a in (xa, ya, xb, yb, xc, yc))
    r0, r1 = r0[keep].astype(np.int64), r1[keep].astype(np.int64)

    def slope(x0, y0_, x1, y1):
        d = y1 - y0_
        return np.where(d > 0, (x1 - x0) / np.where(d > 0, d, 1.0), 0.0)

    s_ac, s_ab, s_bc = slope(xa, ya, xc, yc), slope(xa, ya, xb, yb), slope(xb, yb, xc, yc)
    counts = r1 - r0 + 1
    tri = np.repeat(np.arange(len(r0)), counts)
    first = np.cumsum(counts) - counts
    row = r0[tri] + (np.arange(tri.size) - first[tri])
    yc_row = y0 + (row + 0.5) * dy
    # a scan line crosses the long edge a-c and, below b, the edge a-b or, above it, b-c
    x_long = xa[tri] + (yc_row - ya[tri]) * s_ac[tri]
    upper = yc_row >= yb[tri]
    x_short = np.where(upper, xb[tri] + (yc_row - yb[tri]) * s_bc[tri], xa[tri] + (yc_row - ya[tri]) * s_ab[tri])
    lo = np.maximum(np.minimum(x_long, x_short), -hx)
    hi = np.minimum(np.maximum(x_long, x_short), hx)
    good = hi > lo
    row, lo, hi = row[good], lo[good], hi[good]
    if row.size == 0:
        return empty
    # merge overlapping intervals row by row: offset rows apart so one running max serves all rows
    off = row * (4.0 * hx + 1.0)
    order = np.argsort(lo + off, kind="stable")
    row, lo, hi, off = row[order], lo[order], hi[order], off[order]
    run = np.maximum.accumulate(hi + off)
    starts = np.ones(row.size, bool)
    starts[1:] = lo[1:] + off[1:] > run[:-1]
    idx = np.flatnonzero(starts)
    ends = np.append(idx[1:], row.size) - 1
    return row[idx], lo[idx], run[ends] - off[idx]


def coverage_grid(
    vertices: np.ndarray,
    triangles: np.ndarray,
    bed: BedGeometry = BedGeometry(),  # noqa: B008 - frozen dataclass, immutable default
    resolution: float = 0.002,
) -> np.ndarray:
    """The cloth's vertical shadow on the bed top as a (ny, nx) bool grid, True where covered.

    Row ``i`` is ``y = -W/2 + (i + 0.5) * W / ny`` and column ``j`` is
    ``x = -L/2 + (j + 0.5) * L / nx``, cells of about ``resolution`` metres (adjusted
    so the grid spans the bed top exactly; ``ny`` is even).  A cell is covered when
    its centre lies under some triangle.  For pictures and debugging;
    :func:`mesh_coverage` does not round to cells along ``x``.
    """
    nx, ny = _grid_shape(bed, resolution)
    row, x0, x1 = _row_spans(vertices, triangles, bed, ny)
    dx = bed.length / nx
    c0 = np.ceil((x0 + bed.length / 2) / dx - 0.5).astype(np.int64)
    c1 = np.floor((x1 + bed.length / 2) / dx - 0.5).astype(np.int64)
    ok = c1 >= c0
    diff = np.zeros((ny, nx + 1), np.int32)
    np.add.at(diff, (row[ok], np.clip(c0[ok], 0, nx)), 1)
    np.add.at(diff, (row[ok], np.clip(c1[ok] + 1, 0, nx)), -1)
    return np.cumsum(diff, axis=1)[:, :nx] > 0


def _row_coverage(vertices, triangles, bed: BedGeometry, resolution: float) -> np.ndarray:
    """Covered fraction of each scan row's length over the bed top, shape (ny,)."""
    _, ny = _grid_shape(bed, resolution)
    row, x0, x1 = _row_spans(vertices, triangles, bed, ny)
    return np.bincount(row, weights=x1 - x0, minlength=ny) / bed.length


def mesh_coverage(
    vertices: np.ndarray,
    triangles: np.ndarray,
    bed: BedGeometry = BedGeometry(),  # noqa: B008 - frozen dataclass, immutable default
    resolution: float = 0.002,
) -> float:
    """Geometric ground-truth coverage: the fraction of the bed top under the cloth mesh.

    ``vertices`` (N, 3) bed-frame metres and ``triangles`` (M, 3) integer vertex
    indices.  Each triangle is projected vertically onto the xy plane; the union of
    the projections counts, so folds and layers count once and holes or gaps between
    triangles count as uncovered (no convex hull); only the part over the bed top
    counts, and only cloth on or above the top plane (within ``BELOW_TOP_TOLERANCE``):
    cloth hanging down a side, or cutting through the mattress edge, covers nothing.
    The union is measured by scan lines ``resolution`` metres apart across
    the bed (see :func:`coverage_grid` for the layout): exactly along each line,
    by the midpoint rule between lines, so there is no pixel growth along the
    cloth's outline; the error is a fraction of ``resolution`` times the outline's
    length at worst, and much less on average.  Returns a float in [0, 1].

    Raises ``ValueError`` for malformed arrays, out-of-range indices or a bad resolution.
    """
    return float(np.clip(_row_coverage(vertices, triangles, bed, resolution).mean(), 0.0, 1.0))


def side_coverage(
    vertices: np.ndarray,
    triangles: np.ndarray,
    bed: BedGeometry,
    side: Side | str,
    resolution: float = 0.002,
) -> float:
    """:func:`mesh_coverage` restricted to the half of the bed top on ``side``.

    ``Side.BOTTOM`` is the half ``y < 0``, ``Side.TOP`` the half ``y > 0`` (the long
    side a robot stands at); used for "is the near side covered enough" labels.
    """
    side = Side.parse(side)
    return coverage_of_sides(vertices, triangles, bed, resolution)[side.value]


def coverage_of_sides(
    vertices: np.ndarray,
    triangles: np.ndarray,
    bed: BedGeometry = BedGeometry(),  # noqa: B008 - frozen dataclass, immutable default
    resolution: float = 0.002,
) -> dict[str, float]:
    """Whole-bed and per-side coverage from one pass:
    ``{"total": ..., "bottom": ..., "top": ...}`` (see :func:`mesh_coverage`, :func:`side_coverage`)."""
    rows = _row_coverage(vertices, triangles, bed, resolution)
    half = rows.size // 2
    out = {"total": rows.mean(), Side.BOTTOM.value: rows[:half].mean(), Side.TOP.value: rows[half:].mean()}
    return {k: float(np.clip(x, 0.0, 1.0)) for k, x in out.items()}


__all__ = ["BELOW_TOP_TOLERANCE", "clip_above", "coverage_grid", "coverage_of_sides", "mesh_coverage", "side_coverage"]
