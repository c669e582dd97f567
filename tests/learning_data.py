"""Synthetic pick-point datasets for the learning tests: no simulator, made in milliseconds.

Each frame is a 640×480 depth image of a tilted plane (the bed seen from the
side) with a raised square "blanket corner" whose tip is the label, and an
RGB image with a red disc at the label — so the labeller, the dataset, the
features and the networks can all be tested end to end.  ``blank_depth=True``
makes the depth image the bare plane (no bump, no noise): only the RGB image
then shows where the label is.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from bedtask.geometry import look_at
from bedtask.learning.dataset_writer import ManifestWriter, make_row, write_images
from bedtask.learning.labels import Label
from bedtask.types import CameraIntrinsics, Observation, Side

W, H = 640, 480
INTR = CameraIntrinsics.from_fovy(W, H, 45.0)
POSE = look_at(np.array([0.0, -0.95, 1.2]), np.array([0.0, 0.0, 0.45]))


def frame(u: float, v: float, covered: float, rng: np.random.Generator,
          blank_depth: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(rgb, depth)`` with a corner-like bump at ``(u, v)`` (``blank_depth``: in the RGB image only)."""
    rows = np.arange(H, dtype=np.float32)[:, None]
    depth = np.repeat(1.35 - 0.35 * rows / H, W, axis=1).astype(np.float32)
    mask = np.zeros((H, W), np.uint8)
    pts = np.array([[u, v], [u - 120, v - 10], [u - 100, v - 110], [u + 10, v - 90]], np.int32)
    cv2.fillConvexPoly(mask, pts, 1)
    depth[mask > 0] -= 0.15 + 0.05 * covered
    depth += rng.normal(0, 0.002, depth.shape).astype(np.float32)
    if blank_depth:
        depth = np.repeat(1.35 - 0.35 * rows / H, W, axis=1).astype(np.float32)
    rgb = np.full((H, W, 3), (30, 40, 140), np.uint8)
    rgb[mask > 0] = (236, 236, 230)
    cv2.circle(rgb, (int(round(u)), int(round(v))), 7, (200, 25, 30), -1)
    return rgb, depth


def tiny_checkpoint(path: Path, kind: str = "grasp", bias=(0.1, -0.2), input: str = "depth") -> Path:
    """A random-weight network with a tiny extractor (not the shipped model) whose output layer ignores its
    input and says ``bias``: the normalised pick point for ``grasp``, the logit for ``success``.  ``input``:
    the image its preprocessing records (``"rgb"``: an RGB network)."""
    import torch

    from bedtask.learning.extractor import ExtractorSpec, build_extractor
    from bedtask.learning.model import save_model
    from bedtask.learning.nets import INPUT_SIZE
    from bedtask.learning.preprocess import Preprocessing
    from bedtask.learning.train import DEFAULT_HEAD, make_net

    torch.manual_seed(0)
    spec = ExtractorSpec(widths=(8, 8, 8), blocks=(1, 1, 1), strides=(2, 2, 1), stem_width=8)
    net = make_net(kind, build_extractor(spec), DEFAULT_HEAD)
    with torch.no_grad():
        net.head.out.weight.zero_()
        net.head.out.bias.copy_(torch.tensor(bias, dtype=torch.float32))
    return save_model(net, path, Preprocessing(size=INPUT_SIZE, input=input))


def make_dataset(root: Path, rollouts: int = 12, frames: int = 3, robots=("hsr", "fetch"), seed: int = 0,
                 first: int = 0, blank_depth: bool = False) -> Path:
    """A dataset folder with ``rollouts`` rollouts of ``frames`` frames per robot; labels move with the pull.
    The rollouts are numbered from ``first``; ``blank_depth``: the label shows in the RGB images only."""
    rng = np.random.default_rng(seed)
    with ManifestWriter(root) as w:
        for robot in robots:
            for r in range(rollouts):
                u0, v0 = rng.uniform(200, 520), rng.uniform(180, 420)
                for p in range(frames):
                    u, v = u0 + 15 * p, v0 + 5 * p
                    cov = min(1.0, 0.6 + 0.15 * p + 0.05 * rng.random())
                    rgb, depth = frame(u, v, cov, rng, blank_depth)
                    obs = Observation(rgb=rgb, depth=depth, intrinsics=INTR, camera_pose=POSE, robot=robot,
                                      side=Side.BOTTOM, timestamp=0.0)
                    label = Label(True, u, v) if p < frames - 1 or r % 4 else Label(False, reason="hidden")
                    row = make_row(robot=robot, blanket="white", seed=first + r, rollout=f"{robot}-{first + r:05d}",
                                   pull=p, obs=obs,
                                   label=label, truth_uv=(u + 1.0, v - 1.0), truth_visible=True, side_coverage=cov,
                                   coverage=cov, threshold=0.9)
                    write_images(root, row, rgb, depth)
                    w.append(row)
    return root
