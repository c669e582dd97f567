"""Camera model, deprojection, the paper's grasp-point rule, workspace, bed geometry, sides."""

import numpy as np
import pytest

from bedtask.errors import InvalidTarget, TargetUnreachable
from bedtask.geometry import (
    Workspace,
    as_point,
    deproject_image,
    deproject_pixel,
    grasp_point_from_depth,
    look_at,
    project,
)
from bedtask.types import BedGeometry, CameraIntrinsics, Observation, Side

BED = BedGeometry()
INTR = CameraIntrinsics.from_fovy(640, 480, 45)


def head_pose(side=Side.BOTTOM):
    return look_at([0.0, side.sign * 0.835, 1.05], [0.0, 0.0, BED.height])


def is_rotation(r):
    return np.allclose(r.T @ r, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(r), 1.0)


# -- camera model -----------------------------------------------------------------

def test_from_fovy():
    assert INTR.fy == pytest.approx(240 / np.tan(np.deg2rad(22.5)))
    assert INTR.fx == INTR.fy
    assert (INTR.cx, INTR.cy) == (319.5, 239.5)
    np.testing.assert_allclose(INTR.K, [[INTR.fx, 0, 319.5], [0, INTR.fy, 239.5], [0, 0, 1]])


def test_project_deproject_round_trip():
    pose = head_pose()
    rng = np.random.default_rng(0)
    for u, v, d in zip(rng.uniform(0, 639, 20), rng.uniform(0, 479, 20), rng.uniform(0.3, 3.0, 20), strict=True):
        p = deproject_pixel(u, v, d, INTR, pose)
        uv, z = project(p, INTR, pose)
        np.testing.assert_allclose(uv, [u, v], atol=1e-6)
        assert z == pytest.approx(d)


def test_project_behind_camera_has_nonpositive_depth():
    pose = head_pose()
    behind = pose.transform(np.array([0.0, 0.0, -1.0]))
    _, z = project(behind, INTR, pose)
    assert z < 0


def test_deproject_image_matches_pixelwise_and_marks_no_return():
    pose = head_pose()
    depth = np.full((480, 640), 1.2, np.float32)
    depth[10, 20] = 0.0
    pts = deproject_image(depth, INTR, pose)
    assert pts.shape == (480, 640, 3)
    np.testing.assert_allclose(pts[100, 300], deproject_pixel(300, 100, 1.2, INTR, pose), atol=1e-5)
    assert np.all(np.isnan(pts[10, 20])) and np.isfinite(pts[11, 20]).all()


def test_look_at_is_proper_and_centres_target():
    target = np.array([0.0, 0.0, BED.height])
    pose = head_pose()
    assert is_rotation(pose.rotation)
    uv, z = project(target, INTR, pose)
    np.testing.assert_allclose(uv, [INTR.cx, INTR.cy], atol=1e-9)
    assert z == pytest.approx(np.linalg.norm(target - pose.position))


def test_look_at_axes_follow_side_convention():
    # From BOTTOM the foot (+x) is on the right of the image and "up" is up; from TOP the foot is on the left.
    foot, above = np.array([0.3, 0.0, BED.height]), np.array([0.0, 0.0, BED.height + 0.2])
    (u_foot, _), _ = project(foot, INTR, head_pose(Side.BOTTOM))
    (_, v_above), _ = project(above, INTR, head_pose(Side.BOTTOM))
    assert u_foot > INTR.cx and v_above < INTR.cy
    (u_foot_top, _), _ = project(foot, INTR, head_pose(Side.TOP))
    assert u_foot_top < INTR.cx


@pytest.mark.parametrize("up", [(0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)])
def test_look_at_straight_down_is_not_degenerate(up):
    pose = look_at([0.0, 0.0, 2.0], [0.0, 0.0, 0.0], up=up)
    assert np.all(np.isfinite(pose.rotation)) and is_rotation(pose.rotation)
    np.testing.assert_allclose(pose.rotation[:, 2], [0, 0, -1])


def test_look_at_along_y_with_y_up_is_not_degenerate():
    pose = look_at([0.0, -1.0, 0.5], [0.0, 1.0, 0.5], up=(0.0, 1.0, 0.0))
    assert np.all(np.isfinite(pose.rotation)) and is_rotation(pose.rotation)


def test_look_at_same_point_raises():
    with pytest.raises(ValueError, match="same point"):
        look_at([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])


# -- grasp point from depth ---------------------------------------------------------

def make_obs(depth):
    h, w = depth.shape
    intr = CameraIntrinsics.from_fovy(w, h, 45)
    return Observation(np.zeros((h, w, 3), np.uint8), depth.astype(np.float32), intr, head_pose(), "t",
                       Side.BOTTOM, 0.0)


def test_grasp_point_plain_rule_averages_valid_depth_in_window():
    depth = np.zeros((480, 640), np.float32)
    depth[90:111, 90:101] = 1.0  # the 21x21 window around (100, 100): left part 1.0 ...
    depth[90:111, 101:111] = 2.0  # ... right part 2.0
    depth[100, 100] = 0.0  # no return: ignored
    depth[95, 95] = np.nan  # not finite: ignored
    depth[0:80, :] = 9.0  # outside the window: ignored
    obs = make_obs(depth)
    window = depth[90:111, 90:111]
    expected = window[np.isfinite(window) & (window > 0)].mean()
    assert 1.0 < expected < 2.0
    p = grasp_point_from_depth(obs, 100.0, 100.0, surface_tol=None)
    np.testing.assert_allclose(p, deproject_pixel(100.0, 100.0, expected, obs.intrinsics, obs.camera_pose))


def test_grasp_point_keeps_to_the_surface_at_the_pick_point():
    """Across a depth edge (cloth at 1.0 m, what lies behind at 1.3 m; a hole on the pick pixel itself) the
    default averages only the surface nearest the pixel, not a point in mid-air between the two."""
    depth = np.full((480, 640), 1.3, np.float32)
    rng = np.random.default_rng(0)
    depth[80:103, 80:103] = 1.0 + rng.uniform(-0.01, 0.01, (23, 23))  # the cloth, ending just past the pixel
    depth[99:102, 99:102] = 0.0  # sensor holes on the corner
    obs = make_obs(depth)
    window = depth[90:111, 90:111]
    cloth = window[(window > 0) & (window < 1.1)]
    p = grasp_point_from_depth(obs, 100.0, 100.0)
    np.testing.assert_allclose(p, deproject_pixel(100.0, 100.0, cloth.mean(), obs.intrinsics, obs.camera_pose),
                               atol=1e-6)
    mixed = grasp_point_from_depth(obs, 100.0, 100.0, surface_tol=None)
    assert np.linalg.norm(mixed - p) > 0.1  # the plain rule lands 10+ cm behind the cloth


def test_grasp_point_with_few_valid_pixels_on_two_surfaces_is_on_one_of_them():
    """Two valid pixels, 30 cm apart in depth: the reference is one of them, never the mid-air mean."""
    depth = np.zeros((480, 640), np.float32)
    depth[100, 101] = 1.0
    depth[100, 98] = 1.3
    obs = make_obs(depth)
    p = grasp_point_from_depth(obs, 100.0, 100.0)
    assert np.all(np.isfinite(p))
    np.testing.assert_allclose(p, deproject_pixel(100.0, 100.0, 1.0, obs.intrinsics, obs.camera_pose), atol=1e-6)


def test_grasp_point_keeps_to_the_surface_next_to_the_image_border():
    depth = np.full((480, 640), 1.3, np.float32)
    depth[470:480, 0:6] = 1.0  # cloth in the bottom-left corner of the image, background elsewhere
    obs = make_obs(depth)
    p = grasp_point_from_depth(obs, 2.0, 477.0)
    np.testing.assert_allclose(p, deproject_pixel(2.0, 477.0, 1.0, obs.intrinsics, obs.camera_pose), atol=1e-6)


def test_grasp_point_window_clipped_at_image_border():
    depth = np.full((480, 640), 1.5, np.float32)
    p = grasp_point_from_depth(make_obs(depth), 0.0, 479.0)
    _, z = project(p, INTR, head_pose())
    assert z == pytest.approx(1.5)


@pytest.mark.parametrize("u, v, match", [
    (np.nan, 10.0, "not finite"),
    (10.0, np.inf, "not finite"),
    (-1.0, 10.0, "outside the 640x480 image"),
    (640.0, 10.0, "outside"),
    (10.0, 480.0, "outside"),
])
def test_grasp_point_bad_pixel(u, v, match):
    with pytest.raises(InvalidTarget, match=match):
        grasp_point_from_depth(make_obs(np.ones((480, 640))), u, v)


def test_grasp_point_no_valid_depth_in_window():
    depth = np.ones((480, 640), np.float32)
    depth[190:211, 290:311] = 0.0
    obs = make_obs(depth)
    with pytest.raises(InvalidTarget, match="no valid depth within 10 px"):
        grasp_point_from_depth(obs, 300.0, 200.0)
    grasp_point_from_depth(obs, 300.0, 200.0, window=11)  # a bigger window reaches valid depth


# -- workspace ------------------------------------------------------------------------

@pytest.mark.parametrize("side", list(Side))
def test_workspace_near_half_reachable_far_edge_not(side):
    ws = Workspace(BED, side)
    z = BED.height + 0.01
    for x in np.linspace(-BED.length / 2, BED.length / 2, 7):
        for y in np.linspace(0.0, BED.width / 2, 5):
            assert ws.contains([x, side.sign * y, z]), (x, y)
        assert not ws.contains([x, -side.sign * BED.width / 2, z])
        assert not ws.contains([x, -side.sign * 0.1, z])
    assert ws.contains([0.0, side.sign * (BED.width / 2 + 0.09), z])  # within the margin
    assert not ws.contains([0.0, side.sign * (BED.width / 2 + 0.11), z])
    assert not ws.contains([BED.length / 2 + 0.11, 0.0, z])
    assert not ws.contains([0.0, 0.0, 0.1]) and not ws.contains([0.0, 0.0, 1.2])


def test_workspace_bounds_mirror():
    lo_b, hi_b = Workspace(BED, Side.BOTTOM).bounds()
    lo_t, hi_t = Workspace(BED, Side.TOP).bounds()
    assert lo_b[1] == pytest.approx(-hi_t[1]) and hi_b[1] == pytest.approx(-lo_t[1])
    assert hi_b[1] == pytest.approx(0.05)


def test_workspace_accepts_side_name():
    assert Workspace(BED, "top").side is Side.TOP
    np.testing.assert_array_equal(Workspace(BED, "bottom").bounds(), Workspace(BED, Side.BOTTOM).bounds())
    with pytest.raises(ValueError, match="expected one of: bottom, top"):
        Workspace(BED, "left")


def test_workspace_check_messages():
    ws = Workspace(BED, Side.BOTTOM)
    p = ws.check([0.1, -0.2, 0.5], "grasp point")
    assert isinstance(p, np.ndarray) and p.dtype == float
    with pytest.raises(TargetUnreachable, match=r"pull target \(0.000, 0.300, 0.500\) m .* from the bottom side"):
        ws.check([0.0, 0.3, 0.5], "pull target")
    with pytest.raises(TargetUnreachable, match=r"y in \[-0.\d+, 0.05\]"):
        ws.check([0.0, 0.3, 0.5])
    with pytest.raises(InvalidTarget, match="grasp point .* not finite"):
        ws.check([np.nan, 0.0, 0.5], "grasp point")
    with pytest.raises(InvalidTarget, match="must have 3 coordinates, got 2"):
        ws.check([0.0, 0.5])


def test_as_point():
    np.testing.assert_array_equal(as_point((1, 2, 3)), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(as_point(np.array([[1.0], [2.0], [3.0]])), [1.0, 2.0, 3.0])
    with pytest.raises(InvalidTarget, match="corner .* not a 3-vector"):
        as_point(["a", "b", "c"], "corner")
    with pytest.raises(InvalidTarget, match="not finite"):
        as_point([0.0, np.inf, 0.0])


# -- bed and sides ----------------------------------------------------------------------

def test_bed_corners():
    c = BED.top_corners
    assert c.shape == (4, 3) and np.all(c[:, 2] == BED.height)
    np.testing.assert_allclose(c[0], [-0.455, -0.335, 0.45])  # head-bottom
    np.testing.assert_allclose(c[2], [0.455, 0.335, 0.45])  # foot-top
    x, y = c[:, 0], c[:, 1]
    signed_area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert signed_area == pytest.approx(BED.area)  # counter-clockwise from above
    assert BED.area == pytest.approx(0.67 * 0.91)


def test_side_corners():
    np.testing.assert_allclose(BED.side_corners(Side.BOTTOM), [[-0.455, -0.335, 0.45], [0.455, -0.335, 0.45]])
    np.testing.assert_allclose(BED.side_corners("top"), [[-0.455, 0.335, 0.45], [0.455, 0.335, 0.45]])
    np.testing.assert_allclose(BED.side_corners(Side.TOP), BED.top_corners[[3, 2]])


def test_contains_xy():
    assert BED.contains_xy(0.45, 0.33)
    assert not BED.contains_xy(0.47, 0.0)
    assert BED.contains_xy(0.47, 0.0, margin=0.02)
    np.testing.assert_array_equal(BED.contains_xy(np.array([0.0, 1.0]), np.array([0.0, 0.0])), [True, False])


def test_side_parse_and_properties():
    assert Side.parse("TOP") is Side.TOP and Side.parse(Side.BOTTOM) is Side.BOTTOM
    assert Side.BOTTOM.sign == -1.0 and Side.TOP.sign == 1.0
    assert Side.TOP.other is Side.BOTTOM and Side.BOTTOM.other is Side.TOP
    with pytest.raises(ValueError, match=r"unknown bed side 'left'; expected one of: bottom, top"):
        Side.parse("left")
    with pytest.raises(ValueError, match="bottom, top"):
        Side.parse(None)


def test_observation_validate():
    obs = make_obs(np.ones((480, 640)))
    obs.validate()
    obs.depth = obs.depth.astype(np.float64)
    with pytest.raises(ValueError, match="depth must be 480x640 float32"):
        obs.validate()
    obs = make_obs(np.ones((480, 640)))
    obs.rgb = np.zeros((480, 640), np.uint8)
    with pytest.raises(ValueError, match="rgb must be 480x640x3 uint8"):
        obs.validate()
