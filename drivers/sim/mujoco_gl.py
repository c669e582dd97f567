"""MuJoCo, imported in one place: headless (EGL) rendering unless ``MUJOCO_GL`` says otherwise."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402

__all__ = ["mujoco"]
