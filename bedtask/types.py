"""Plain data types shared by the task, the strategies and every driver.

Conventions (see ``docs/``):

* The **bed frame** has its origin on the floor under the centre of the bed,
  ``z`` up.  ``x`` runs along the bed's length from the head (``x = -L/2``,
  where the blanket is fixed) to the foot (``x = +L/2``); ``y`` runs across
  the width from the ``bottom`` long side (``y = -W/2``) to the ``top`` long
  side (``y = +W/2``).  The bed top is the plane ``z = H``.
* Units are metres, seconds and radians.  Pixels are ``(u, v)`` =
  ``(column, row)`` with the origin at the top-left pixel centre.
* Depth images are float32 metres with ``0`` meaning "no return".
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


class Side(str, enum.Enum):
    """A long side of the bed, where a robot can stand.

    ``BOTTOM`` is the side at ``y = -W/2`` and ``TOP`` the side at ``y = +W/2``
    (the names of the authors' code).  Seen from ``BOTTOM`` the foot of the bed
    is on the right of the head camera's image; seen from ``TOP`` it is on the
    left, which is why a horizontal mirror simulates the opposite side.
    """

    BOTTOM = "bottom"
    TOP = "top"

    @property
    def sign(self) -> float:
        """``-1`` for ``BOTTOM`` and ``+1`` for ``TOP``: the sign of ``y`` on that side."""
        return -1.0 if self is Side.BOTTOM else 1.0

    @property
    def other(self) -> Side:
        """The opposite long side."""
        return Side.TOP if self is Side.BOTTOM else Side.BOTTOM

    @classmethod
    def parse(cls, value: str | Side) -> Side:
        """Return the side named ``value`` or raise ``ValueError`` naming the accepted ones."""
        if isinstance(value, Side):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            raise ValueError(
                f"unknown bed side {value!r}; expected one of: {', '.join(s.value for s in cls)}"
            ) from None


@dataclass(frozen=True)
class BedGeometry:
    """The bed's top surface, in the bed frame.

    Defaults are the paper's quarter-scale bed: 67 cm wide, 91 cm long, 45 cm high.
    """

    width: float = 0.67
    length: float = 0.91
    height: float = 0.45

    @property
    def top_corners(self) -> np.ndarray:
        """The four corners of the top surface, shape (4, 3), in the order
        head-bottom, foot-bottom, foot-top, head-top (counter-clockwise seen from above)."""
        hx, hy, z = self.length / 2, self.width / 2, self.height
        return np.array([[-hx, -hy, z], [hx, -hy, z], [hx, hy, z], [-hx, hy, z]])

    @property
    def area(self) -> float:
        """Area of the top surface in square metres."""
        return self.width * self.length

    def side_corners(self, side: Side) -> np.ndarray:
        """The two top corners on ``side``: (head corner, foot corner), shape (2, 3)."""
        side = Side.parse(side)
        hx, z = self.length / 2, self.height
        y = side.sign * self.width / 2
        return np.array([[-hx, y, z], [hx, y, z]])

    def contains_xy(self, x: np.ndarray | float, y: np.ndarray | float, margin: float = 0.0):
        """Whether ``(x, y)`` lies over the top surface, grown by ``margin`` metres."""
        return (np.abs(x) <= self.length / 2 + margin) & (np.abs(y) <= self.width / 2 + margin)


@dataclass(frozen=True)
class CameraIntrinsics:
    """A pinhole camera: focal lengths and principal point in pixels, image size.

    ``fx``/``fy``/``cx``/``cy`` follow OpenCV/ROS ``CameraInfo.K``.  An optional
    ``depth_range`` (near, far) in metres records the sensor's working range.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    depth_range: tuple[float, float] = (0.0, float("inf"))

    @property
    def K(self) -> np.ndarray:  # noqa: N802 - the conventional name
        """The 3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_fovy(cls, width: int, height: int, fovy_deg: float, **kw) -> CameraIntrinsics:
        """Square pixels, principal point at the image centre, vertical field of view ``fovy_deg``."""
        f = (height / 2.0) / np.tan(np.deg2rad(fovy_deg) / 2.0)
        return cls(width, height, float(f), float(f), (width - 1) / 2.0, (height - 1) / 2.0, **kw)

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {
            "width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
            "cx": self.cx, "cy": self.cy, "depth_range": list(self.depth_range),
        }


@dataclass(frozen=True)
class Pose:
    """A rigid transform: ``position`` (3,) and rotation matrix ``rotation`` (3, 3).

    For a camera, ``rotation`` maps camera-frame vectors to the parent frame and the
    camera frame is the optical one of ROS/OpenCV: ``x`` right, ``y`` down, ``z`` forward.
    """

    position: np.ndarray
    rotation: np.ndarray

    def transform(self, points: np.ndarray) -> np.ndarray:
        """Map points (..., 3) from this frame to the parent frame."""
        return np.asarray(points) @ self.rotation.T + self.position

    def inverse_transform(self, points: np.ndarray) -> np.ndarray:
        """Map points (..., 3) from the parent frame into this frame."""
        return (np.asarray(points) - self.position) @ self.rotation

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {"position": self.position.tolist(), "rotation": self.rotation.tolist()}


@dataclass
class Observation:
    """One RGB-D capture from a robot's head camera (or the top-down camera).

    ``rgb`` is H×W×3 uint8, ``depth`` H×W float32 metres with 0 for no return,
    registered to ``rgb``.  ``camera_pose`` maps the optical frame to the bed frame.
    ``timestamp`` is the robot clock (simulated seconds for a simulated robot).
    ``info`` carries driver-specific extras (never required by the task).
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    camera_pose: Pose
    robot: str
    side: Side | None
    timestamp: float
    info: dict = field(default_factory=dict)

    def validate(self) -> None:
        """Raise ``ValueError`` naming what is wrong with the arrays' shapes or types."""
        h, w = self.intrinsics.height, self.intrinsics.width
        if self.rgb.shape != (h, w, 3) or self.rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be {h}x{w}x3 uint8, got {self.rgb.shape} {self.rgb.dtype}")
        if self.depth.shape != (h, w) or self.depth.dtype != np.float32:
            raise ValueError(f"depth must be {h}x{w} float32, got {self.depth.shape} {self.depth.dtype}")


@dataclass(frozen=True)
class PickPoint:
    """A pick point in image pixels, as chosen by a strategy."""

    u: float
    v: float

    def as_int(self) -> tuple[int, int]:
        """The nearest pixel ``(u, v)``."""
        return int(round(self.u)), int(round(self.v))


class ActionState(str, enum.Enum):
    """Where a non-blocking driver action stands."""

    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def done(self) -> bool:
        """True once the action can no longer change."""
        return self is not ActionState.RUNNING


@dataclass(frozen=True)
class ActionFeedback:
    """What one ``poll()`` of a running action reports.

    ``progress`` runs from 0 to 1; ``phase`` names the current stage
    (e.g. ``"approach"``, ``"lift"``, ``"pull"``); ``robot_time`` is the simulated
    or measured robot seconds spent on the action so far.
    """

    state: ActionState
    progress: float
    phase: str
    robot_time: float
    message: str = ""


@dataclass
class GraspResult:
    """The outcome of a finished grasp-and-pull.

    ``grasp_point`` is the 3-D point the gripper closed at (bed frame);
    ``release_point`` where it let go; ``pulled`` the distance the cloth was
    pulled before release; ``slipped`` whether the cloth slipped (then
    ``release_point`` is where the slip happened).
    """

    grasp_point: np.ndarray
    target: np.ndarray
    release_point: np.ndarray
    pulled: float
    robot_time: float
    wall_time: float
    slipped: bool = False
    info: dict = field(default_factory=dict)
