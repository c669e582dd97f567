"""Image files: RGB as PNG, depth as 16-bit PNG in millimetres (the ROS/OpenNI convention).

Depth 0 means "no return" both in memory (metres, float32) and on disk.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

#: Largest depth a 16-bit millimetre PNG can hold, in metres.
MAX_DEPTH_M = 65.535


def save_rgb(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an H×W×3 uint8 RGB image as PNG; returns the path."""
    path = Path(path)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"{path}: rgb must be HxWx3 uint8, got {rgb.shape} {rgb.dtype}")
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"could not write {path}")
    return path


def load_rgb(path: str | Path) -> np.ndarray:
    """Read a PNG/JPEG as H×W×3 uint8 RGB."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise OSError(f"could not read image {path}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def save_depth(path: str | Path, depth: np.ndarray) -> Path:
    """Write float32 metres as a 16-bit PNG in millimetres (rounded; 0 stays 0 = no return)."""
    path = Path(path)
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"{path}: depth must be HxW, got shape {d.shape}")
    d = np.where(np.isfinite(d) & (d > 0), d, 0.0)
    if d.max(initial=0.0) > MAX_DEPTH_M:
        raise ValueError(f"{path}: depth {d.max():.1f} m does not fit a 16-bit millimetre PNG")
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.round(d * 1000.0).astype(np.uint16)):
        raise OSError(f"could not write {path}")
    return path


def load_depth(path: str | Path) -> np.ndarray:
    """Read a 16-bit millimetre PNG as float32 metres."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise OSError(f"could not read depth image {path}")
    if img.dtype != np.uint16 or img.ndim != 2:
        raise ValueError(f"{path}: expected a single-channel 16-bit PNG, got {img.dtype} {img.shape}")
    return img.astype(np.float32) / 1000.0


def colorize_depth(depth: np.ndarray, near: float = 0.6, far: float = 1.6) -> np.ndarray:
    """A human-readable RGB rendering of a depth image (near = bright); no-return pixels black."""
    d = np.asarray(depth, np.float32)
    valid = np.isfinite(d) & (d > 0)
    g = np.zeros(d.shape, np.uint8)
    g[valid] = (255 * (1.0 - np.clip((d[valid] - near) / (far - near), 0, 1))).astype(np.uint8)
    out = cv2.cvtColor(cv2.applyColorMap(g, cv2.COLORMAP_BONE), cv2.COLOR_BGR2RGB)
    out[~valid] = 0
    return out
