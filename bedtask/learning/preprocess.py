"""Depth (and RGB) preprocessing and data augmentation of the paper's Section 4.1.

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

**RGB** (``Preprocessing(input="rgb")``, the paper's Section 5.3.1 network "trained identically but on
the RGB images"): the 8-bit colour image is already 3 channels on the [0, 255] scale the extractor
expects (it normalises with its own mean and std), so :func:`preprocess_rgb` only resizes it, as step
4.  The same augmentation applies channel by channel: the noise is drawn per pixel and channel, a dot
sets all three channels of its pixel (black, or black or white), the mirror flips the whole image.
Which image a network takes (``obs.depth`` or ``obs.rgb``) is its preprocessing's ``input``
(:func:`image_of`); a checkpoint that does not record one takes depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: The paper's depth cut-off, metres.
DEPTH_CUTOFF = 1.4

#: The images a network can take: the depth image (the paper's, the default) or the RGB image.
INPUTS = ("depth", "rgb")


@dataclass(frozen=True)
class Preprocessing:
    """Parameters of :func:`preprocess_depth` (or, with ``input="rgb"``, :func:`preprocess_rgb`); stored in
    checkpoints so a model carries its own preprocessing.  ``cutoff`` only applies to depth."""

    cutoff: float = DEPTH_CUTOFF
    size: tuple[int, int] = (448, 448)
    input: str = "depth"

    def __post_init__(self) -> None:
        if self.input not in INPUTS:
            raise ValueError(f"preprocessing input must be one of {', '.join(INPUTS)}, got {self.input!r}")

    def to_dict(self) -> dict:
        """JSON-friendly form; ``input`` is written only when it is not depth, so that a depth network's
        record (and its feature-cache key) is what it was before RGB existed."""
        d = {"cutoff": self.cutoff, "size": list(self.size)}
        if self.input != "depth":
            d["input"] = self.input
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Preprocessing:
        """Inverse of :meth:`to_dict` (no ``input``: depth)."""
        return cls(float(d["cutoff"]), tuple(int(x) for x in d["size"]), str(d.get("input", "depth")))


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
    """Steps 3-4 on an already scaled (and possibly augmented) single-channel image; an H×W×3 (RGB) image
    is only resized."""
    img = np.clip(scaled, 0, 255).astype(np.float32)
    w, h = prep.size
    img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    if img.ndim == 3:
        return img
    return np.repeat(img[..., None], 3, axis=2)


def scale_rgb(rgb: np.ndarray) -> np.ndarray:
    """An H×W×3 uint8 RGB image as float32 in [0, 255] (the RGB analogue of :func:`scale_depth`)."""
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise ValueError(f"rgb must be an HxWx3 uint8 image, got shape {a.shape} {a.dtype}")
    return a.astype(np.float32)


def preprocess_rgb(rgb: np.ndarray, prep: Preprocessing = Preprocessing(input="rgb")) -> np.ndarray:  # noqa: B008
    """The network input for an RGB image: H'×W'×3 float32 in [0, 255], the image resized (step 4)."""
    return to_network_input(scale_rgb(rgb), prep)


def scale_image(image: np.ndarray, prep: Preprocessing) -> np.ndarray:
    """:func:`scale_depth` or :func:`scale_rgb`, by ``prep.input``: the image augmentation works on."""
    if prep.input == "rgb":
        return scale_rgb(image)
    return scale_depth(image, prep.cutoff)


def preprocess_image(image: np.ndarray, prep: Preprocessing) -> np.ndarray:
    """:func:`preprocess_depth` or :func:`preprocess_rgb`, by ``prep.input``."""
    if prep.input == "rgb":
        return preprocess_rgb(image, prep)
    return preprocess_depth(image, prep)


def image_of(obs, prep: Preprocessing) -> np.ndarray:
    """The image of an observation (anything with ``rgb`` and ``depth``) a network of ``prep`` takes."""
    return obs.rgb if prep.input == "rgb" else obs.depth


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
    values = np.where(rng.random(int(mask.sum())) < 0.5, 0.0, 255.0)
    out[mask] = values if out.ndim == 2 else values[:, None]  # an RGB dot: all channels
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
    """The paper's 10× augmentation of one scaled depth image (0-255, H×W) — or RGB image (H×W×3) — and its
    label (u, v).

    Returns a list of ``(name, image, label)``: the original and its four noisy
    copies, then the same five mirrored.
    """
    if scaled.ndim != 2 and not (scaled.ndim == 3 and scaled.shape[2] == 3):
        raise ValueError(f"augment expects a single-channel HxW (or an HxWx3 RGB) image, got shape {scaled.shape}")
    base = np.asarray(scaled, np.float32)
    five = [("original", base, (float(label[0]), float(label[1])))]
    five += [(name, fn(base, rng), five[0][2]) for name, fn in NOISE_VARIANTS.items()]
    out = list(five)
    for name, img, lab in five:
        m, mlab = mirror(img, lab)
        out.append((f"{name}+mirror", m, mlab))
    return out
