"""Tests of coverage: the simulation's mesh ground truth (bedtask_drivers.sim.coverage) and image coverage
(bedtask.coverage) on synthetic top-down images.

The images are rendered here with numpy: every (super-sampled) pixel's ray is
intersected with the bed-top plane ``z = bed.height``; the bed top is painted as
the dark-blue sheet under uneven lighting, the rest as floor, and blankets are
bed-frame polygons (with holes) whose covered area is known analytically.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pytest

from bedtask.coverage import (
    SHEET_HSV,
    CoverageResult,
    detect_bed_region,
    draw_coverage,
    image_coverage,
    segment_sheet,
)
from bedtask.geometry import look_at, project
from bedtask.types import BedGeometry, CameraIntrinsics, Observation, Pose, Side
from bedtask_drivers.sim.coverage import coverage_grid, coverage_of_sides, mesh_coverage, side_coverage

BED = BedGeometry()
L, W, H = BED.length, BED.width, BED.height

SHEET = (25, 35, 95)
WHITE = (235, 235, 228)
TEAL = (0, 128, 128)
SKY = (120, 170, 230)
YELLOW = (240, 215, 60)
FLOOR = (120, 105, 90)


# --------------------------------------------------------------------------- mesh helpers


def grid_mesh(x0, x1, y0, y1, nx, ny, z=H):
    """A flat rectangular grid of (nx x ny) cells, two triangles each."""
    xs, ys = np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1)
    gx, gy = np.meshgrid(xs, ys)
    verts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], -1)
    idx = np.arange(verts.shape[0]).reshape(ny + 1, nx + 1)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]
    tris = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return verts, tris


def grid_cell_tri_index(nx, ny, i, j):
    """Row-major cell k = j * nx + i has triangles k and nx*ny + k."""
    k = j * nx + i
    return [k, nx * ny + k]


# --------------------------------------------------------------------------- mesh coverage


def test_flat_grid_exactly_covering_the_bed():
    v, t = grid_mesh(-L / 2, L / 2, -W / 2, W / 2, 20, 15)
    assert mesh_coverage(v, t) == pytest.approx(1.0, abs=1e-3)


def test_grid_larger_than_the_bed_is_clipped():
    v, t = grid_mesh(-1.0, 1.0, -0.8, 0.8, 10, 8)
    assert mesh_coverage(v, t) == pytest.approx(1.0, abs=1e-6)


def test_half_the_bed():
    v, t = grid_mesh(-L / 2 - 0.1, 0.0, -W / 2 - 0.1, W / 2 + 0.1, 12, 10)
    assert mesh_coverage(v, t) == pytest.approx(0.5, abs=1e-3)


def test_grid_partly_off_the_foot():
    v, t = grid_mesh(0.3, 0.8, -0.5, 0.5, 10, 10)
    assert mesh_coverage(v, t) == pytest.approx((L / 2 - 0.3) / L, abs=1e-3)


def test_hole_reduces_coverage_by_its_area():
    nx, ny = 24, 18  # 5 cm cells over [-0.6, 0.6] x [-0.45, 0.45]
    v, t = grid_mesh(-0.6, 0.6, -0.45, 0.45, nx, ny)
    assert mesh_coverage(v, t) == pytest.approx(1.0, abs=1e-6)
    drop = [k for i in range(10, 14) for j in range(7, 11) for k in grid_cell_tri_index(nx, ny, i, j)]
    keep = np.setdiff1d(np.arange(len(t)), drop)
    hole = 0.2 * 0.2
    assert mesh_coverage(v, t[keep]) == pytest.approx(1.0 - hole / BED.area, abs=1e-3)
    # a single triangle missing: a diagonal-edged hole of half a cell
    one = np.delete(t, grid_cell_tri_index(nx, ny, 12, 9)[0], axis=0)
    assert mesh_coverage(v, one) == pytest.approx(1.0 - 0.5 * 0.05**2 / BED.area, abs=3e-4)


def test_folded_grid_counts_once():
    # a grid over [-L/2, 0.2] folded back over itself at x = 0 (a grid line): two layers over [-0.2, 0]
    dx = (L / 2) / 25
    v, t = grid_mesh(-L / 2, 11 * dx, -W / 2, W / 2, 36, 20)
    folded = v.copy()
    over = folded[:, 0] > 0
    folded[over, 0] = -folded[over, 0]
    folded[over, 2] += 0.01
    assert mesh_coverage(folded, t) == pytest.approx(0.5, abs=1e-3)
    # partially overlapping separate layers: the union, not the sum
    v1, t1 = grid_mesh(-L / 2, 0.0, -W / 2, W / 2, 10, 10)
    v2, t2 = grid_mesh(-0.2, 0.1, -W / 2, W / 2, 10, 10, z=H + 0.02)
    v12 = np.concatenate([v1, v2])
    t12 = np.concatenate([t1, t2 + len(v1)])
    assert mesh_coverage(v12, t12) == pytest.approx((L / 2 + 0.1) / L, abs=1e-3)


def test_triangle_off_the_bed_covers_nothing():
    v = np.array([[1.0, 0.0, 0.0], [1.3, 0.0, 0.0], [1.1, 0.3, 0.0]])
    assert mesh_coverage(v, np.array([[0, 1, 2]])) == 0.0
    assert mesh_coverage(np.zeros((0, 3)), np.zeros((0, 3), int)) == 0.0


def test_rotated_rectangle_inside_the_bed_has_its_area():
    v, t = grid_mesh(-0.2, 0.2, -0.15, 0.15, 8, 6)
    th = np.deg2rad(27.0)
    rot = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    v = v @ rot.T + [0.03, -0.02, 0]
    assert mesh_coverage(v, t) == pytest.approx(0.4 * 0.3 / BED.area, rel=3e-3)


def test_vertical_triangles_cover_nothing():
    v = np.array([[0.0, -0.3, H], [0.0, 0.3, H], [0.0, 0.3, H + 0.3], [0.0, -0.3, H + 0.3]])
    assert mesh_coverage(v, np.array([[0, 1, 2], [0, 2, 3]])) == 0.0
    flat = np.array([[-0.3, 0.0, H], [0.3, 0.0, H], [0.1, 0.0, H + 0.2]])  # a wall along x
    assert mesh_coverage(flat, np.array([[0, 1, 2]])) == 0.0


def crumpled_mesh(seed=3):
    """About 1000 triangles: a jittered, wavy grid partly folded back over itself."""
    rng = np.random.default_rng(seed)
    v, t = grid_mesh(-0.5, 0.4, -0.4, 0.3, 25, 20)
    v = v + rng.normal(0, 0.01, v.shape)
    v[:, 0] += 0.08 * np.sin(6 * v[:, 1])
    over = v[:, 0] > 0.25
    v[over, 0] = 0.5 - v[over, 0]  # fold the foot end back
    return v, t


def test_matches_brute_force_point_sampling():
    v, t = crumpled_mesh()
    # sample points on a regular 2.5 mm lattice over the bed top, test them against every triangle
    xs = -L / 2 + (np.arange(364) + 0.5) * (L / 364)
    ys = -W / 2 + (np.arange(268) + 0.5) * (W / 268)
    px, py = (a.ravel() for a in np.meshgrid(xs, ys))
    covered = np.zeros(px.size, bool)
    a, b, c = v[t[:, 0], :2], v[t[:, 1], :2], v[t[:, 2], :2]
    for k in range(len(t)):
        lo, hi = np.minimum(np.minimum(a[k], b[k]), c[k]), np.maximum(np.maximum(a[k], b[k]), c[k])
        cand = np.flatnonzero((px >= lo[0]) & (px <= hi[0]) & (py >= lo[1]) & (py <= hi[1]))
        q = np.stack([px[cand], py[cand]], -1)

        def side(p0, p1, q=q):
            return (p1[0] - p0[0]) * (q[:, 1] - p0[1]) - (p1[1] - p0[1]) * (q[:, 0] - p0[0])

        s1, s2, s3 = side(a[k], b[k]), side(b[k], c[k]), side(c[k], a[k])
        inside = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
        covered[cand[inside]] = True
    brute = covered.mean()
    assert 0.4 < brute < 0.9
    assert mesh_coverage(v, t) == pytest.approx(brute, abs=2e-3)
    grid = coverage_grid(v, t, BED, resolution=L / 364)
    assert grid.shape == (268, 364)
    assert np.mean(grid.ravel() != covered) < 5e-3


def test_coverage_converges_with_resolution_on_a_crumpled_mesh():
    v, t = crumpled_mesh()
    coarse, fine = mesh_coverage(v, t, resolution=0.004), mesh_coverage(v, t, resolution=0.001)
    assert 0.5 < fine < 1.0
    assert coarse == pytest.approx(fine, abs=2e-3)
    assert mesh_coverage(v, t) == pytest.approx(fine, abs=1e-3)


def test_side_coverage_halves():
    v, t = grid_mesh(-L / 2, L / 2, -W / 2 - 0.05, 0.0, 10, 6)
    assert side_coverage(v, t, BED, Side.BOTTOM) == pytest.approx(1.0, abs=1e-6)
    assert side_coverage(v, t, BED, "top") == pytest.approx(0.0, abs=1e-6)
    assert mesh_coverage(v, t) == pytest.approx(0.5, abs=1e-6)
    # an edge parallel to the scan rows is resolved to half a row (1 mm) at worst
    v, t = grid_mesh(-L / 2, L / 2, -W / 2 - 0.05, -0.0013, 10, 6)
    half_row = 0.5 * 0.002 / (W / 2)
    assert side_coverage(v, t, BED, "top") == pytest.approx(0.0, abs=1e-6)
    assert side_coverage(v, t, BED, "bottom") == pytest.approx(1.0 - 0.0013 / (W / 2), abs=half_row)
    assert side_coverage(v, t, BED, "bottom", resolution=0.0005) == pytest.approx(1.0 - 0.0013 / (W / 2), abs=1e-3)
    v, t = grid_mesh(-L / 2, L / 2, -W / 2, W / 4, 10, 6)
    sides = coverage_of_sides(v, t, BED)
    assert sides["bottom"] == pytest.approx(1.0, abs=1e-3)
    assert sides["top"] == pytest.approx(0.5, abs=1e-3)
    assert sides["total"] == pytest.approx(0.75, abs=1e-3)
    assert side_coverage(v, t, BED, Side.TOP) == pytest.approx(sides["top"])


def test_coverage_grid_layout():
    v, t = grid_mesh(-L / 2, 0.0, -W / 2, 0.0, 4, 4)  # the head-bottom quarter
    g = coverage_grid(v, t, BED, resolution=0.01)
    assert g.shape == (round(W / 0.01 / 2) * 2, round(L / 0.01))
    ny, nx = g.shape
    assert g[: ny // 2 - 1, : nx // 2 - 1].all() and not g[ny // 2 + 1:, :].any() and not g[:, nx // 2 + 1:].any()


@pytest.mark.parametrize(
    ("verts", "tris", "match"),
    [
        (np.zeros((3, 2)), np.array([[0, 1, 2]]), r"vertices must be an \(N, 3\)"),
        (np.full((3, 3), np.nan), np.array([[0, 1, 2]]), "finite"),
        (np.zeros((3, 3)), np.array([[0.0, 1.0, 2.0]]), "integer"),
        (np.zeros((3, 3)), np.array([[0, 1, 3]]), "3 vertices"),
        (np.zeros((3, 3)), np.array([0, 1, 2]), r"\(M, 3\)"),
    ],
)
def test_bad_meshes_raise(verts, tris, match):
    with pytest.raises(ValueError, match=match):
        mesh_coverage(verts, tris)


def test_bad_resolution_and_side_raise():
    v, t = grid_mesh(-0.1, 0.1, -0.1, 0.1, 1, 1)
    with pytest.raises(ValueError, match="resolution"):
        mesh_coverage(v, t, resolution=0.0)
    with pytest.raises(ValueError, match="bed side"):
        side_coverage(v, t, BED, "left")


# --------------------------------------------------------------------------- synthetic top-down images


INTR = CameraIntrinsics.from_fovy(640, 480, 45.0)
OVERHEAD = look_at([0.0, 0.0, 2.0], [0.0, 0.0, H])
OBLIQUE = look_at([0.25, -0.55, 1.85], [0.0, 0.0, H])


class Blanket:
    """A bed-frame polygon (outer ring plus holes) painted with a colour or a pattern."""

    def __init__(self, outer, holes=(), colour=WHITE, pattern=None):
        self.outer = np.asarray(outer, float)
        self.holes = [np.asarray(h, float) for h in holes]
        self.colour = colour
        self.pattern = pattern

    def contains(self, x, y):
        inside = np.zeros(x.shape, bool)
        for ring in [self.outer, *self.holes]:  # even-odd rule over all rings
            xi, yi = ring[:, 0], ring[:, 1]
            xj, yj = np.roll(xi, -1), np.roll(yi, -1)
            for a, b, c, d in zip(xi, yi, xj, yj, strict=True):
                if b == d:
                    continue
                crosses = (b > y) != (d > y)
                inside ^= crosses & (x < (c - a) * (y - b) / (d - b) + a)
        return inside

    def colours(self, x, y):
        if self.pattern is not None:
            return self.pattern(x, y)
        return np.broadcast_to(np.array(self.colour, float), (*x.shape, 3))

    def area_on_bed(self):
        return clipped_area(self.outer) - sum(clipped_area(h) for h in self.holes)


def stripes(x, y):
    """Yellow and sky-blue stripes, slanted."""
    on = np.sin(2 * np.pi * (x + 0.4 * y) / 0.09) > 0
    return np.where(on[..., None], np.array(YELLOW, float), np.array(SKY, float))


def clipped_area(ring):
    """Area of a polygon clipped to the bed top rectangle (Sutherland-Hodgman, then shoelace)."""
    pts = [tuple(p) for p in ring]
    for axis, bound, keep_less in ((0, L / 2, True), (0, -L / 2, False), (1, W / 2, True), (1, -W / 2, False)):
        def inside(p, axis=axis, bound=bound, keep_less=keep_less):
            return p[axis] <= bound if keep_less else p[axis] >= bound

        out = []
        for k in range(len(pts)):
            p, q = pts[k - 1], pts[k]
            if inside(q):
                if not inside(p):
                    out.append(_cut(p, q, axis, bound))
                out.append(q)
            elif inside(p):
                out.append(_cut(p, q, axis, bound))
        pts = out
        if not pts:
            return 0.0
    a = np.array(pts)
    return 0.5 * abs(np.dot(a[:, 0], np.roll(a[:, 1], -1)) - np.dot(a[:, 1], np.roll(a[:, 0], -1)))


def _cut(p, q, axis, bound):
    s = (bound - p[axis]) / (q[axis] - p[axis])
    return (p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1]))


def shading(x, y):
    """Uneven lighting: a gradient along the bed, a soft shadow and a ripple (about 0.5 to 1.45)."""
    return (
        1.0 + 0.35 * x / (L / 2)
        - 0.35 * np.exp(-((x + 0.15) ** 2 + (y - 0.12) ** 2) / 0.01)
        + 0.08 * np.sin(9 * y)
    )


def render(blankets=(), pose=OVERHEAD, intr=INTR, ss=2, seed=0):
    """A top-down RGB image of the bed with ``blankets`` lying on the bed-top plane."""
    us = (np.arange(intr.width * ss) + 0.5) / ss - 0.5
    vs = (np.arange(intr.height * ss) + 0.5) / ss - 0.5
    uu, vv = np.meshgrid(us, vs)
    d = np.stack([(uu - intr.cx) / intr.fx, (vv - intr.cy) / intr.fy, np.ones_like(uu)], -1) @ pose.rotation.T
    t = (H - pose.position[2]) / d[..., 2]
    x, y = pose.position[0] + t * d[..., 0], pose.position[1] + t * d[..., 1]
    shade = shading(x, y)[..., None]
    img = np.where(BED.contains_xy(x, y)[..., None], np.array(SHEET, float) * shade, np.array(FLOOR, float))
    for b in blankets:
        m = b.contains(x, y)
        img[m] = (b.colours(x, y) * np.minimum(shade, 1.3))[m]
    img = img.reshape(intr.height, ss, intr.width, ss, 3).mean(axis=(1, 3))
    img += np.random.default_rng(seed).normal(0, 2.0, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def observation(rgb, pose=OVERHEAD, intr=INTR):
    return Observation(
        rgb=rgb, depth=np.zeros(rgb.shape[:2], np.float32), intrinsics=intr, camera_pose=pose,
        robot="topdown", side=None, timestamp=0.0,
    )


OVERHANG = 0.12
FULL = [(-L / 2 - OVERHANG, -W / 2 - OVERHANG), (L / 2 + OVERHANG, -W / 2 - OVERHANG),
        (L / 2 + OVERHANG, W / 2 + OVERHANG), (-L / 2 - OVERHANG, W / 2 + OVERHANG)]

CASES = {
    "empty": [],
    "white_30": [Blanket([(-L / 2 - 0.15, -0.5), (-L / 2 + 0.3 * L, -0.5), (-L / 2 + 0.3 * L, 0.5),
                          (-L / 2 - 0.15, 0.5)], colour=WHITE)],
    "teal_70": [Blanket([(-0.6, -0.45), (0.12, -0.42), (0.26, 0.02), (0.02, 0.5), (-0.6, 0.48)], colour=TEAL)],
    "stripes_diagonal": [Blanket([(-0.6, -0.5), (0.3, -0.5), (-0.15, 0.5), (-0.6, 0.5)], pattern=stripes)],
    "stripes_100": [Blanket(FULL, pattern=stripes)],
    "white_hole": [Blanket(FULL, holes=[[(-0.12, -0.1), (0.2, -0.16), (0.16, 0.12), (-0.1, 0.09)]], colour=WHITE)],
    "teal_hole_at_edge": [Blanket([(-0.6, -0.45), (0.3, -0.45), (0.3, 0.45), (-0.6, 0.45)],
                                  holes=[[(0.05, 0.2), (0.2, 0.2), (0.2, 0.4), (0.05, 0.4)]], colour=TEAL)],
}


VIEWS = {"overhead": OVERHEAD, "oblique": OBLIQUE}


@functools.cache
def _rendered(name, view):
    img = render(CASES[name], pose=VIEWS[view])
    img.setflags(write=False)
    return img


def rendered(name, view="overhead"):
    """A (cached) rendering of case ``name`` from ``view``; a fresh writable copy."""
    return _rendered(name, view).copy()


def analytic_coverage(blankets):
    return sum(b.area_on_bed() for b in blankets) / BED.area  # the cases use one blanket each


def test_analytic_areas_of_the_cases():
    assert analytic_coverage(CASES["empty"]) == 0.0
    assert analytic_coverage(CASES["white_30"]) == pytest.approx(0.3)
    assert analytic_coverage(CASES["stripes_100"]) == pytest.approx(1.0)
    assert 0.6 < analytic_coverage(CASES["teal_70"]) < 0.8


@pytest.mark.parametrize("name", sorted(CASES))
def test_image_coverage_matches_analytic_overhead(name):
    blankets = CASES[name]
    res = image_coverage(observation(rendered(name)), BED)
    assert isinstance(res, CoverageResult)
    assert res.coverage == pytest.approx(analytic_coverage(blankets), abs=0.01)


@pytest.mark.parametrize("name", ["empty", "teal_70", "stripes_diagonal", "white_hole"])
def test_image_coverage_matches_analytic_oblique(name):
    blankets = CASES[name]
    res = image_coverage(observation(rendered(name, "oblique"), pose=OBLIQUE), BED)
    assert res.coverage == pytest.approx(analytic_coverage(blankets), abs=0.01)


def test_image_coverage_result_fields():
    rgb = rendered("white_hole")
    res = image_coverage(observation(rgb), BED)
    uv, _ = project(BED.top_corners, INTR, OVERHEAD)
    np.testing.assert_allclose(res.bed_polygon, uv)
    assert res.uncovered_mask.shape == (480, 640) and res.uncovered_mask.dtype == bool
    assert not res.uncovered_mask[~res.bed_mask].any()
    assert len(res.uncovered_contours) == 1  # the hole in the blanket is the one uncovered region
    c = res.uncovered_contours[0]
    assert c.ndim == 2 and c.shape[1] == 2
    # the hole's centre is inside the reported contour
    centre, _ = project(np.array([0.035, -0.01, H]), INTR, OVERHEAD)
    u, v = np.round(centre).astype(int)
    assert res.uncovered_mask[v, u]
    assert res.percent == pytest.approx(100 * res.coverage)


def test_edge_band_absorbs_small_calibration_error_and_blur():
    # the camera believed 2 px off along both image axes: the bed outline overlaps the floor
    d = 2.0 / INTR.fx * (OVERHEAD.position[2] - H)
    off = Pose(OVERHEAD.position + np.array([d, d, 0.0]), OVERHEAD.rotation)
    assert image_coverage(observation(rendered("empty"), pose=off), BED).coverage < 0.005
    assert image_coverage(observation(rendered("empty"), pose=off), BED, edge_px=0).coverage > 0.01
    blurred = cv2.GaussianBlur(rendered("teal_70"), (0, 0), 1.5)
    assert image_coverage(observation(blurred), BED).coverage == pytest.approx(
        analytic_coverage(CASES["teal_70"]), abs=0.01
    )


def test_blanket_with_sheet_coloured_specks_ignores_them():
    rgb = rendered("stripes_100")
    rng = np.random.default_rng(5)
    for u, v in rng.integers([260, 180], [380, 300], size=(20, 2)):
        rgb[v: v + 2, u: u + 2] = SHEET
    res = image_coverage(observation(rgb), BED)
    assert res.coverage == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("shade", [0.45, 0.6, 1.0, 1.4, 1.75])
def test_dark_blue_sheet_is_sheet_in_shadow_and_highlight(shade):
    rng = np.random.default_rng(0)
    patch = np.clip(np.array(SHEET) * shade + rng.normal(0, 2.0, (40, 40, 3)), 0, 255).astype(np.uint8)
    assert segment_sheet(patch).mean() > 0.99


@pytest.mark.parametrize("colour", [WHITE, TEAL, SKY, YELLOW, FLOOR, (128, 128, 128)])
@pytest.mark.parametrize("shade", [0.5, 1.0, 1.3])
def test_blanket_colours_are_not_sheet(colour, shade):
    rng = np.random.default_rng(1)
    patch = np.clip(np.array(colour) * shade + rng.normal(0, 2.0, (40, 40, 3)), 0, 255).astype(np.uint8)
    assert segment_sheet(patch).mean() < 0.01


def _corner_error(found, truth):
    """Largest corner distance under the best cyclic order (either direction)."""
    best = np.inf
    for cand in (found, found[::-1]):
        for k in range(4):
            best = min(best, np.abs(np.roll(cand, k, axis=0) - truth).max())
    return best


@pytest.mark.parametrize("view", ["overhead", "oblique"])
def test_detect_bed_region_recovers_projected_corners(view):
    truth, _ = project(BED.top_corners, INTR, VIEWS[view])
    found = detect_bed_region(rendered("empty", view))
    assert found.shape == (4, 2)
    assert _corner_error(found, truth) < 1.5
    # clockwise on screen, from the corner nearest the image's top-left
    assert np.argmin(found.sum(axis=1)) == 0
    (a, b), (c, d) = found[1] - found[0], found[2] - found[1]
    assert a * d - b * c > 0


def test_uncalibrated_coverage_with_detected_bed_region():
    poly = detect_bed_region(rendered("empty", "oblique"))
    blankets = CASES["teal_70"]
    res = image_coverage(render(blankets, pose=OBLIQUE, seed=4), BED, bed_polygon=poly)
    assert res.coverage == pytest.approx(analytic_coverage(blankets), abs=0.01)


def test_draw_coverage_overlays_outline_and_leaves_input_alone():
    rgb = rendered("white_hole")
    before = rgb.copy()
    res = image_coverage(observation(rgb), BED)
    out = draw_coverage(rgb, res)
    assert out.shape == rgb.shape and out.dtype == np.uint8
    np.testing.assert_array_equal(rgb, before)
    u, v = np.round(res.bed_polygon[0]).astype(int)
    assert out[v, u, 1] > 200 and out[v, u, 0] < 100  # green outline at a corner
    assert not np.array_equal(out, rgb)
    np.testing.assert_array_equal(res.draw(rgb), out)


# --------------------------------------------------------------------------- bad input


def test_bad_images_raise():
    rgb = rendered("empty")
    with pytest.raises(ValueError, match="uint8"):
        image_coverage(observation(rgb.astype(np.float32)), BED)
    with pytest.raises(ValueError, match="HxWx3"):
        image_coverage(observation(rgb[..., 0]), BED)
    with pytest.raises(ValueError, match="intrinsics"):
        image_coverage(observation(np.ascontiguousarray(rgb[::2, ::2])), BED)
    with pytest.raises(ValueError, match="needs bed_polygon"):
        image_coverage(rgb, BED)
    with pytest.raises(ValueError, match="Observation"):
        image_coverage(rgb.tolist(), BED)
    with pytest.raises(ValueError, match=r"bed_polygon must be \(4, 2\)"):
        image_coverage(rgb, BED, bed_polygon=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="cyclic order"):
        image_coverage(rgb, BED, bed_polygon=[[100, 100], [500, 400], [500, 100], [100, 400]])
    with pytest.raises(ValueError, match="sheet_hsv"):
        image_coverage(observation(rgb), BED, sheet_hsv=((130, 0, 0), (100, 255, 255)))
    with pytest.raises(ValueError, match="min_area"):
        image_coverage(observation(rgb), BED, min_area=2.0)


def test_bed_not_in_view_raises():
    rgb = rendered("empty")
    away = look_at([0.0, 0.0, 2.0], [0.0, 0.0, 3.0], up=(1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="behind the camera"):
        image_coverage(observation(rgb, pose=away), BED)
    close = look_at([0.0, 0.0, 1.0], [0.0, 0.0, H])
    with pytest.raises(ValueError, match=r"top corner projects to pixel .* outside the 640x480 image"):
        image_coverage(observation(rgb, pose=close), BED)
    with pytest.raises(ValueError, match="outside the 640x480 image"):
        image_coverage(rgb, BED, bed_polygon=[[10, 10], [700, 10], [600, 400], [10, 400]])


def test_detect_bed_region_without_a_bed_raises():
    floor = np.full((480, 640, 3), FLOOR, np.uint8)
    with pytest.raises(ValueError, match="no sheet-coloured"):
        detect_bed_region(floor)
    speck = floor.copy()
    speck[100:110, 100:110] = SHEET
    with pytest.raises(ValueError, match="is the bed in view"):
        detect_bed_region(speck)


def test_default_sheet_range_is_documented_shape():
    assert np.asarray(SHEET_HSV).shape == (2, 3)
