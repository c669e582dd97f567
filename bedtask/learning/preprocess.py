"""Depth preprocessing and data augmentation of the paper's Section 4.1.

Preprocessing (:func:`preprocess_depth`), in the paper's order:

1. depth beyond 1.4 m from the head camera is set to 0 (background noise);
2. depth is scaled into [0, 255], matching the scale of the RGB images the
   pre-trained weights saw;
3. the single channel is triplicated;
4. the image is resized to the network's input (448 × 448 for the paper's YOLO).

Augmentation (:func:`augment`) makes 10 images from each one: the original and
four noisy copies — uniform noise in [-4, 4], Gaussian noise σ = 15, black dots
on 0.4 % of the pixels, black-or-white dots on 0.4 % — each also mirrored
about the vertical axis with its label mirrored (which simulates the opposite
side of the bed).  Noise is applied to the scaled 0-255 image; every function
takes an explicit ``numpy.random.Generator``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: The paper's depth cut-off, metres.
DEPTH_CUTOFF = 1.4


@dataclass(frozen=True)
class Preprocessing:
    """Parameters of :func:`preprocess_depth`; stored in checkpoints so a model carries its own preprocessing."""

    cutoff: float = DEPTH_CUTOFF
    size: tuple[int, int] = (448, 448)

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {"cutoff": self.cutoff, "size": list(self.size)}

    @classmethod
    def from_dict(cls, d: dict) -> Preprocessing:
        """Inverse of :meth:`to_dict`."""
        return cls(float(d["cutoff"]), tuple(int(x) for x in d["size"]))


def scale_depth(depth: np.ndarray, cutoff: float = DEPTH_CUTOFF) -> np.ndarray:
    """Steps 1-2: metres -> float32 in [0, 255]; no return, non-finite and beyond ``cutoff`` -> 0."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"depth must be an HxW image, got shape {d.shape}")
    if not cutoff > 0:
        raise ValueError(f"cutoff must be positive, got {cutoff}")
    out = np.where(np.isfinite(d) & (d > 0) & (d <= cutoff), d, 0.0).astype(np.float32)
    return out * np.float32(255.0 / cutoff)


def preprocess_depth(depth: np.ndarray, prep: Preprocessing = Preprocessing()) -> np.ndarray:  # noqa: B008
    """The network input for a depth image: H'×W'×3 float32 in [0, 255] (steps 1-4)."""
    img = scale_depth(depth, prep.cutoff)
    return to_network_input(img, prep)


def to_network_input(scaled: np.ndarray, prep: Preprocessing = Preprocessing()) -> np.ndarray:  # noqa: B008
    """Steps 3-4 on an already scaled (and possibly augmented) single-channel image."""
    img = np.clip(scaled, 0, 255).astype(np.float32)
    w, h = prep.size
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    return np.repeat(img[..., None], 3, axis=2)


# ----------------------------------------------------------------------------- augmentation

def uniform_noise(img: np.ndarray, rng: np.random.Generator, low: float = -4.0, high: float = 4.0) -> np.ndarray:
    """Add noise uniform in [low, high] to every pixel, clip to [0, 255]."""
    return np.clip(img + rng.uniform(low, high, img.shape).astype(np.float32), 0, 255)


def gaussian_noise(img: np.ndarray, rng: np.random.Generator, sigma: float = 15.0) -> np.ndarray:
    """Add zero-mean Gaussian noise of standard deviation ``sigma``, clip to [0, 255]."""
    return np.clip(img + rng.normal(0.0, sigma, img.shape).astype(np.float32), 0, 255)


def _dot_mask(shape: tuple[int, ...], rng: np.random.Generator, fraction: float) -> np.ndarray:
    n = int(round(fraction * shape[0] * shape[1]))
    idx = rng.choice(shape[0] * shape[1], size=n, replace=False)
    mask = np.zeros(shape[0] * shape[1], bool)
    mask[idx] = True
    return mask.reshape(shape[:2])


def black_dots(img: np.ndarray, rng: np.random.Generator, fraction: float = 0.004) -> np.ndarray:
    """Set ``fraction`` of the pixels (chosen at random) to 0."""
    out = img.copy()
    out[_dot_mask(img.shape, rng, fraction)] = 0
    return out


def black_white_dots(img: np.ndarray, rng: np.random.Generator, fraction: float = 0.004) -> np.ndarray:
    """Set ``fraction`` of the pixels to 0 or 255 (each with probability 1/2)."""
    out = img.copy()
    mask = _dot_mask(img.shape, rng, fraction)
    out[mask] = np.where(rng.random(int(mask.sum())) < 0.5, 0.0, 255.0)
    return out


def mirror(img: np.ndarray, label: tuple[float, float] | None, width: int | None = None):
    """Mirror about the vertical axis; the label ``(u, v)`` becomes ``(width - 1 - u, v)``."""
    out = img[:, ::-1].copy()
    if label is None:
        return out, None
    w = img.shape[1] if width is None else width
    return out, (float(w - 1 - label[0]), float(label[1]))


#: The four noisy variants of the paper, in order.
NOISE_VARIANTS = {
    "uniform": uniform_noise,
    "gaussian": gaussian_noise,
    "black_dots": black_dots,
    "black_white_dots": black_white_dots,
}


def augment(scaled: np.ndarray, label: tuple[float, float], rng: np.random.Generator):
    """The paper's 10× augmentation of one scaled depth image (0-255, H×W) and its label (u, v).

    Returns a list of ``(name, image, label)``: the original and its four noisy
    copies, then the same five mirrored.
    """
    if scaled.ndim != 2:
        raise ValueError(f"augment expects a single-channel HxW image, got shape {scaled.shape}")
    base = np.asarray(scaled, np.float32)
    five = [("original", base, (float(label[0]), float(label[1])))]
    five += [(name, fn(base, rng), five[0][2]) for name, fn in NOISE_VARIANTS.items()]
    out = list(five)
    for name, img, lab in five:
        m, mlab = mirror(img, lab)
        out.append((f"{name}+mirror", m, mlab))
    return out
