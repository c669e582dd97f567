"""Automatic pick-point labels from the red corner mark in the RGB image (the paper's Section 4.1).

The training blanket is white with a red mark at each free corner.  The
authors found the mark by colour in the RGB frame and used its pixel as the
label of the depth frame taken at the same time; the network never sees
the colour.  :func:`label_from_rgb` does the same with OpenCV:

1. segment red in HSV (hue near 0/180, saturated, not dark): :func:`red_mask`;
2. clean the mask (a 3×3 opening) and split it into connected blobs;
   blobs smaller than ``min_area`` pixels are specks;
3. deproject each blob with the depth image and the camera pose (the median
   of its pixels' bed-frame points) and keep the blobs over the robot's half
   of the bed top, grown by ``margin`` (10 cm, the margin of
   :class:`~bedtask.geometry.Workspace`) so that a corner draped over the
   bed's edge counts — the corner the robot could pull;
4. the label is the centroid of the kept blob nearest to the robot
   (horizontal distance to the camera), the same rule that defines the
   "nearest free corner" in the simulator.

No simulator state is read.  The mark is a disc of 3 cm radius centred on
the corner, so a fully visible quarter-disc has its centroid about 1.3 cm
from the corner along each edge; that, a partly hidden mark and a hidden one
are the labeller's own error, which collection measures against the truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..geometry import deproject_image
from ..types import BedGeometry, Observation, Side

#: HSV ranges (OpenCV: hue 0-180) of the red mark: both ends of the hue circle.
RED_HSV = (((0, 110, 60), (8, 255, 255)), ((170, 110, 60), (180, 255, 255)))

#: The labeller's settings (:func:`label_from_rgb`'s keywords besides the robot's reach), recorded with a
#: dataset so that ``bedtask relabel`` can tell labels made by another labeller.  A margin of 10 cm keeps
#: the corners that hang over the bed's edge.  Two marks on the robot's half whose distances from the camera
#: differ by less than ``ambiguous_within`` (m) make the frame ambiguous: it is kept unlabelled, with the reason.
LABELLER = {"min_area": 6, "margin": 0.10, "ambiguous_within": 0.01}


@dataclass(frozen=True)
class Label:
    """A label: ``found`` with the pixel ``(u, v)``, or not found with the ``reason``.

    ``candidates`` lists every red blob considered (pixel centroid, area,
    bed-frame point, whether it lies over the robot's half).
    """

    found: bool
    u: float | None = None
    v: float | None = None
    reason: str = ""
    candidates: list[dict] = field(default_factory=list)

    @property
    def uv(self) -> tuple[float, float] | None:
        """``(u, v)`` when found, else ``None``."""
        return (self.u, self.v) if self.found else None


def red_mask(rgb: np.ndarray, hsv_ranges=RED_HSV) -> np.ndarray:
    """Boolean H×W mask of the red pixels of an RGB uint8 image."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb must be an HxWx3 uint8 image, got {rgb.shape} {rgb.dtype}")
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    mask = np.zeros(rgb.shape[:2], np.uint8)
    for lo, hi in hsv_ranges:
        mask |= cv2.inRange(hsv, np.array(lo, np.uint8), np.array(hi, np.uint8))
    return mask > 0


def label_from_rgb(obs: Observation, side: Side | str, bed: BedGeometry | None = None,
                   reach_beyond_centre: float = 0.05, min_area: int = LABELLER["min_area"],
                   margin: float = LABELLER["margin"],
                   ambiguous_within: float = LABELLER["ambiguous_within"]) -> Label:
    """The pick-point label of ``obs``: the red mark nearest the robot on its half of the bed.

    ``reach_beyond_centre`` (m) extends the robot's half past the centre line
    as :class:`~bedtask.geometry.Workspace` does; ``margin`` (m) lets a blob
    hang that far over the bed's edge (a corner draped over the side), as far
    as the robot's workspace reaches.  Two marks on the half nearly as near as each other (distances within
    ``ambiguous_within`` m) are ambiguous: no label, with the reason.
    Never raises for a well-formed observation; a mark that is not there is
    ``Label(found=False, reason=...)``.
    """
    side = Side.parse(side)
    bed = bed or BedGeometry()
    mask = red_mask(obs.rgb).astype(np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, comp, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return Label(False, reason="no red mark in the image")
    pts = deproject_image(obs.depth, obs.intrinsics, obs.camera_pose)
    valid = np.isfinite(obs.depth) & (obs.depth > 0)
    eye = np.asarray(obs.camera_pose.position, float)
    cands = []
    for k in range(1, n):
        area = int(stats[k, cv2.CC_STAT_AREA])
        if area < min_area:
            continue
        sel = (comp == k) & valid
        cu, cv_ = float(cents[k][0]), float(cents[k][1])
        cand = {"uv": [round(cu, 2), round(cv_, 2)], "area": area, "xyz": None, "on_half": False}
        if np.count_nonzero(sel) >= max(3, area // 4):
            xyz = np.median(pts[sel], axis=0)
            on_half = (bool(bed.contains_xy(xyz[0], xyz[1], margin))
                       and side.sign * xyz[1] >= -reach_beyond_centre)
            cand.update(xyz=[round(float(c), 4) for c in xyz], on_half=on_half,
                        dist=float(np.hypot(*(xyz[:2] - eye[:2]))))
        cands.append(cand)
    if not cands:
        return Label(False, reason=f"only red specks (under {min_area} px)")
    ok = [c for c in cands if c["on_half"]]
    if not ok:
        return Label(False, reason="no red mark over the robot's half of the bed", candidates=cands)
    ok.sort(key=lambda c: c["dist"])
    best = ok[0]
    if len(ok) > 1 and ok[1]["dist"] - best["dist"] < ambiguous_within:
        return Label(False, reason=f"ambiguous: two red marks {best['dist']:.3f} and {ok[1]['dist']:.3f} m from the "
                                   f"camera (within {ambiguous_within:g} m)", candidates=cands)
    return Label(True, best["uv"][0], best["uv"][1], candidates=cands)
