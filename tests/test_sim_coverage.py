"""The image coverage metric (top-down camera, contours) agrees with the cloth-mesh ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from bedtask.coverage import image_coverage
from bedtask.types import Observation
from bedtask_drivers.sim import BedWorld, GraspModel


def top_observation(world: BedWorld) -> Observation:
    rgb, depth = world.render("top")
    intr, pose = world.top_camera()
    return Observation(rgb, depth, intr, pose, "sim", None, 0.0)


def pull(world: BedWorld, vertex: int, target) -> None:
    gen = world.grasp_pull_steps(world.vertices()[vertex], np.asarray(target, float), np.random.default_rng(0))
    try:
        while True:
            next(gen)
    except StopIteration:
        pass


def blanket_states():
    """20+ seeded states from a folded-back blanket to a made bed, on all three blankets."""
    no_fail = GraspModel(miss_prob=0.0, slip_prob=0.0)
    for blanket, seeds in (("white", range(5)), ("yb", range(8, 11)), ("teal", range(11, 14))):
        world = BedWorld(blanket, grasp=no_fail)
        world.reset_flat()
        world.settle(0.6)
        yield f"{blanket}-flat", world
        for seed in seeds:
            world.toss(np.random.default_rng(seed))
            yield f"{blanket}-toss{seed}", world
            if seed % 2 == 0:
                # pull the free corner nearest the bottom side to the bottom foot corner
                c = world.corner_positions()
                k = int(np.argmin(c[:, 1]))
                pull(world, world.free_corners[k], [world.bed.length / 2 + 0.02, -world.bed.width / 2 - 0.02, 0.46])
                yield f"{blanket}-toss{seed}-pulled", world
        if blanket == "white":
            # fold the free end back over the head: low coverage
            world.reset_flat()
            world.settle(0.4)
            mid = world.free_corners[0] + world.ny // 2
            pull(world, mid, [-0.30, 0.0, 0.50])
            yield "white-folded-back", world
        world.close()


@pytest.mark.slow
def test_image_and_mesh_coverage_agree_within_2_points():
    rows = []
    for name, world in blanket_states():
        img = image_coverage(top_observation(world)).coverage
        mesh = world.coverage()
        rows.append((name, img, mesh))
    report = "\n".join(f"{n:24s} image {i:6.3f} mesh {m:6.3f} diff {100 * (i - m):+5.2f} pp" for n, i, m in rows)
    assert len(rows) >= 20, report
    meshes = np.array([m for _, _, m in rows])
    assert meshes.min() < 0.45 and meshes.max() > 0.97, "states must span low to full coverage\n" + report
    worst = max(abs(i - m) for _, i, m in rows)
    assert worst <= 0.02, report
    print(report)


@pytest.mark.slow
@pytest.mark.parametrize("blanket", ["white", "yb", "teal"])
def test_flat_blanket_is_full_coverage(blanket):
    world = BedWorld(blanket)
    world.reset_flat()
    world.settle(0.6)
    assert world.coverage() > 0.98
    assert image_coverage(top_observation(world)).coverage > 0.97
    world.close()
