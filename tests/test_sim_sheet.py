"""The white sheet pinned beneath the teal blanket (paper, Section 5.3.1): rendered on the underside, render only."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bedtask.coverage import image_coverage
from bedtask.errors import ConfigError
from bedtask.types import Observation, Side
from bedtask_drivers.sim import BedWorld, get_blanket
from bedtask_drivers.sim.cameras import head_camera_pose
from bedtask_drivers.sim.scene import UNDERSIDE_MATERIAL, scene_assets, scene_xml

#: a toss that leaves the teal blanket folded over, its underside facing both sides' cameras
FOLDED_SEED = 1


def near_white(rgb: np.ndarray) -> np.ndarray:
    x = rgb.astype(int)
    return (x.min(axis=2) > 150) & (x.max(axis=2) - x.min(axis=2) < 40)


def teal_coloured(rgb: np.ndarray) -> np.ndarray:
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    return (np.abs(hsv[..., 0].astype(int) - 90) < 12) & (hsv[..., 1] > 100)


def red(rgb: np.ndarray) -> np.ndarray:
    x = rgb.astype(int)
    return (x[..., 0] > 140) & (x[..., 1] < 90) & (x[..., 2] < 90)


def top_observation(world: BedWorld) -> Observation:
    rgb, depth = world.render("top")
    intr, pose = world.top_camera()
    return Observation(rgb, depth, intr, pose, "sim", None, 0.0)


def head_views(world: BedWorld) -> dict:
    views = {}
    for side in (Side.BOTTOM, Side.TOP):
        world.set_head_camera(head_camera_pose(world.bed, side, 1.2, 0.6), 45.0)
        views[side] = world.render("head")
    return views


@pytest.fixture(scope="module")
def folded():
    """The same folded teal state in a world with the sheet and in one without (``underside_rgb=None``)."""
    sheet, bare = BedWorld("teal"), BedWorld(get_blanket("teal", underside_rgb=None))
    sheet.toss(np.random.default_rng(FOLDED_SEED))
    state = sheet.get_state()
    for w in (sheet, bare):
        w.set_state(state)
    yield sheet, bare
    sheet.close()
    bare.close()


def test_presets_only_teal_has_a_sheet_and_it_can_be_turned_off():
    white, yb, teal = (get_blanket(n) for n in ("white", "yb", "teal"))
    assert white.underside_rgb is None and yb.underside_rgb is None
    assert teal.underside_rgb == white.rgb  # off-white like the training blanket
    assert teal.with_(underside_rgb=None).underside_rgb is None
    assert get_blanket("teal", underside_rgb=None).underside_texture() is None
    assert get_blanket("yb", underside_rgb=[250, 250, 250]).underside_rgb == (250, 250, 250)
    with pytest.raises(ConfigError, match="underside_rgb"):
        get_blanket("teal", underside_rgb=(300, 0, 0))


def test_white_and_yb_models_are_untouched():
    """No sheet for white and yb: the model and its textures are what they were (so are physics and images)."""
    from bedtask.types import BedGeometry
    from bedtask_drivers.sim.config import PhysicsConfig

    for name in ("white", "yb"):
        b = get_blanket(name)
        assert UNDERSIDE_MATERIAL not in scene_xml(b, BedGeometry(), PhysicsConfig(), 64, 48)
        assert list(scene_assets(b)) == ["blanket.png"]
    teal = get_blanket("teal")
    assert UNDERSIDE_MATERIAL in scene_xml(teal, BedGeometry(), PhysicsConfig(), 64, 48)
    off = teal.with_(underside_rgb=None)
    assert UNDERSIDE_MATERIAL not in scene_xml(off, BedGeometry(), PhysicsConfig(), 64, 48)
    world = BedWorld("white", width=64, height=48)
    assert world.underside is None
    world.close()


def test_underside_texture_is_off_white_without_marks():
    teal, white = get_blanket("teal"), get_blanket("white")
    tex = teal.underside_texture()
    assert tex.shape == teal.texture().shape
    assert np.abs(tex.reshape(-1, 3).mean(0) - white.texture().reshape(-1, 3).mean(0)).max() < 4
    assert not red(tex).any()
    assert tex.reshape(-1, 3).min() > 180


def test_folded_teal_shows_its_white_underside(folded):
    sheet, bare = folded
    with_sheet, without = head_views(sheet), head_views(bare)
    for side in (Side.BOTTOM, Side.TOP):
        rgb, _ = with_sheet[side]
        rgb0, _ = without[side]
        blanket = teal_coloured(rgb0)  # the blanket's pixels, from the same state without the sheet
        assert blanket.sum() > 20000
        white = (near_white(rgb) & blanket).sum()
        assert white > 2000, f"{side.name}: only {white} white pixels where the fold shows the underside"
        assert near_white(rgb0).sum() == 0  # without the sheet nothing in the scene is white
        assert not red(rgb).any()  # the labeller's red marks never appear on teal


def test_sheet_is_render_only(folded):
    """Same triangles, other material: depth is byte for byte the blanket's, and so is the physics."""
    sheet, bare = folded
    with_sheet, without = head_views(sheet), head_views(bare)
    for side in (Side.BOTTOM, Side.TOP):
        assert np.array_equal(with_sheet[side][1], without[side][1])
        assert not np.array_equal(with_sheet[side][0], without[side][0])
    assert np.array_equal(sheet.render("top")[1], bare.render("top")[1])
    state = sheet.get_state()
    for w in (sheet, bare):
        w._step(10)
    assert np.array_equal(sheet.vertices(), bare.vertices())
    for w in (sheet, bare):
        w.set_state(state)


def test_white_underside_counts_as_covered(folded):
    sheet, bare = folded
    obs = top_observation(sheet)
    assert near_white(obs.rgb).sum() > 2000  # the fold is seen from above too
    res = image_coverage(obs)
    assert not (near_white(obs.rgb) & res.uncovered_mask).any()
    assert res.coverage == pytest.approx(image_coverage(top_observation(bare)).coverage, abs=0.005)
    assert res.coverage == pytest.approx(sheet.coverage(), abs=0.02)


def test_flat_teal_shows_a_thin_white_edge(folded):
    """Lying flat, only the sheet's edge peeks out along the blanket's rim: a few pixels, no more."""
    sheet, bare = folded
    state = sheet.get_state()
    for w in (sheet, bare):
        w.reset_flat()
    rgb, _ = head_views(sheet)[Side.BOTTOM]
    rgb0, _ = head_views(bare)[Side.BOTTOM]
    assert 5 <= near_white(rgb).sum() < 500 and near_white(rgb0).sum() == 0
    assert image_coverage(top_observation(sheet)).coverage > 0.97
    for w in (sheet, bare):
        w.set_state(state)
