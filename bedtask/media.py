"""Images of a run, for people: where the robot picked, where it pulled, what coverage it reached.

:class:`ImageSink` writes PNGs into one folder under a per-rollout prefix; the
behaviours call it when a run is started with ``--images`` (it is absent
otherwise, and nothing is drawn).  The drawing helpers only annotate copies.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import cv2
import numpy as np

from .geometry import project
from .imageio import save_rgb
from .types import Observation


class ImageSink:
    """Writes ``<folder>/<prefix>_<name>.png`` (the folder is made with the first image); :attr:`prefix` is set
    by the runner per rollout."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.prefix = "run"
        self.written: list[Path] = []

    def save(self, name: str, rgb: np.ndarray) -> Path | None:
        """Write the RGB image ``rgb`` (H×W×3 uint8) as ``<prefix>_<name>.png`` and return its path.

        A picture must never stop a run: a failed write is warned about and returns ``None``.
        """
        path = self.folder / f"{self.prefix}_{name}.png"
        try:
            save_rgb(path, np.ascontiguousarray(rgb))
        except (OSError, ValueError) as exc:
            warnings.warn(f"image not saved: {exc}", RuntimeWarning, stacklevel=2)
            return None
        self.written.append(path)
        return path


def draw_attempt(obs: Observation, pick_uv=None, target_xyz=None, grasp_xyz=None, text: str = "") -> np.ndarray:
    """A copy of the head image with the pick point (red cross), the 3-D grasp point and pull
    target projected back into it (yellow arrow), and ``text`` in the top-left corner."""
    out = np.ascontiguousarray(obs.rgb.copy())
    if pick_uv is not None and np.all(np.isfinite(pick_uv)):
        u, v = (int(round(c)) for c in pick_uv)
        cv2.drawMarker(out, (u, v), (255, 0, 0), cv2.MARKER_CROSS, 18, 2)
    if grasp_xyz is not None and target_xyz is not None:
        uv, z = project(np.array([grasp_xyz, target_xyz], float), obs.intrinsics, obs.camera_pose)
        if np.all(z > 0) and np.all(np.isfinite(uv)):
            a, b = (tuple(int(round(c)) for c in p) for p in uv)
            cv2.arrowedLine(out, a, b, (255, 220, 0), 2, cv2.LINE_AA, tipLength=0.08)
    if text:
        scale = max(0.45, out.shape[0] / 900)
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        cv2.rectangle(out, (4, 4), (12 + tw, 12 + th + base), (0, 0, 0), -1)
        cv2.putText(out, text, (8, 8 + th), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return out
