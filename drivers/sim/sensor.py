"""A PrimeSense/Xtion-like RGB-D sensor model applied to ideal rendered depth.

Both robots of the paper carry a PrimeSense-class head camera: 640×480,
about 58°×45° field of view, a working range of roughly 0.5–3.5 m.  Its depth
comes from structured light, which gives it a characteristic error model that
this module reproduces on top of MuJoCo's exact z-buffer:

* **disparity quantisation** — depth is ``b·f/d`` with the disparity ``d``
  quantised to 1/8 px, so the depth step grows as ``z² / (8 b f)``
  (≈3 mm at 1 m);
* **axial noise** — zero-mean Gaussian with ``σ(z) = 1.2 mm + 1.9 mm·(z − 0.4)²``
  (Nguyen, Izadi & Lovell 2012, measured on Kinect v1);
* **holes** — no return outside the range limits, at grazing incidence, in the
  projector's shadow beside depth discontinuities, and in small random blobs.

Everything is driven by an explicit ``numpy.random.Generator`` so a seeded
simulation gives bit-identical observations.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from bedtask.types import CameraIntrinsics


@dataclass(frozen=True)
class DepthSensorModel:
    """Parameters of the structured-light depth error model (defaults: PrimeSense Carmine 1.09-like)."""

    width: int = 640
    height: int = 480
    fovy_deg: float = 45.0
    near: float = 0.5
    far: float = 3.5
    baseline: float = 0.075
    subpixel: float = 1.0 / 8.0
    noise_a: float = 0.0012
    noise_b: float = 0.0019
    grazing_cos: float = 0.12
    shadow_jump: float = 0.04
    shadow_px: int = 3
    dropout_rate: float = 0.0015
    rgb_noise: float = 2.0
    enabled: bool = True

    def intrinsics(self) -> CameraIntrinsics:
        """The camera matrix of this sensor (square pixels, centred principal point)."""
        return CameraIntrinsics.from_fovy(self.width, self.height, self.fovy_deg, depth_range=(self.near, self.far))

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Turn an ideal float depth image (metres) into what the sensor would report."""
        z = depth.astype(np.float32, copy=True)
        if not self.enabled:
            z[(z < self.near) | (z > self.far)] = 0.0
            return z
        h, w = z.shape
        invalid = (z < self.near) | (z > self.far) | ~np.isfinite(z)

        # grazing incidence: surface normal nearly perpendicular to the viewing ray
        f = (self.height / 2) / np.tan(np.deg2rad(self.fovy_deg) / 2)
        gz_u = cv2.Sobel(z, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        gz_v = cv2.Sobel(z, cv2.CV_32F, 0, 1, ksize=3) / 8.0
        # slope of depth per metre of lateral displacement; cos(incidence) ~ 1/sqrt(1+slope^2)
        scale = np.float32(f) / np.maximum(z, np.float32(1e-3))
        slope2 = (gz_u * gz_u + gz_v * gz_v) * (scale * scale)
        # cos(incidence) < c  <=>  1 + slope^2 > 1 / c^2
        invalid |= slope2 > np.float32(1.0 / self.grazing_cos**2 - 1.0)

        # projector shadow: the projector sits to the side of the IR camera, so pixels just to one
        # side of a near-to-far depth jump see no pattern
        jump = np.zeros_like(invalid)
        dz = z[:, 1:] - z[:, :-1]
        jump[:, 1:] = dz > self.shadow_jump
        if self.shadow_px > 1:
            kernel = np.ones((1, self.shadow_px), np.uint8)
            jump = cv2.dilate(jump.astype(np.uint8), kernel, anchor=(0, 0)).astype(bool)
        jy, jx = np.nonzero(jump)
        keep = rng.random(jy.size) < 0.8
        invalid[jy[keep], jx[keep]] = True

        # axial noise, then disparity quantisation (all in float32)
        sigma = np.float32(self.noise_a) + np.float32(self.noise_b) * (z - np.float32(0.4)) ** 2
        z += sigma * rng.standard_normal((h, w), dtype=np.float32)
        bf = np.float32(self.baseline * f)
        step = np.float32(self.subpixel)
        disparity = np.round(bf / np.maximum(z, np.float32(1e-3)) / step) * step
        z = bf / np.maximum(disparity, np.float32(1e-6))
        invalid |= (z < self.near) | (z > self.far)  # the range limits apply to what the sensor measures

        # small random dropout blobs
        n_seeds = rng.binomial(h * w, self.dropout_rate / 9.0)
        if n_seeds:
            seeds = np.zeros((h, w), np.uint8)
            seeds[rng.integers(0, h, n_seeds), rng.integers(0, w, n_seeds)] = 1
            invalid |= cv2.dilate(seeds, np.ones((3, 3), np.uint8)).astype(bool)

        z[invalid] = 0.0
        return z

    def apply_rgb(self, rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Add the colour camera's sensor noise."""
        if not self.enabled or self.rgb_noise <= 0:
            return rgb
        # one noise value per pixel shared by the three channels (luminance noise), integer maths
        noise = (rng.standard_normal(rgb.shape[:2], dtype=np.float32) * np.float32(self.rgb_noise)).astype(np.int16)
        out = rgb.astype(np.int16)
        out += noise[..., None]
        return np.clip(out, 0, 255).astype(np.uint8)
