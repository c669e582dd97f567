"""The simulation's settings: physics (:class:`PhysicsConfig`) and how grasps fail (:class:`GraspModel`)."""

from __future__ import annotations

from dataclasses import dataclass

from bedtask.errors import ConfigError

#: how the blanket's head end may be held (:attr:`PhysicsConfig.head_pin`)
HEAD_PINS = ("row", "corners")


@dataclass(frozen=True)
class PhysicsConfig:
    """Simulation settings.  ``dt`` and ``iterations`` trade accuracy for speed (docs/reference/performance.md)."""

    dt: float = 0.02
    iterations: int = 25
    solver: str = "CG"
    #: settle time after a toss or a release, simulated seconds
    settle_time: float = 0.4
    #: ... and longer, while the cloth's vertices still move faster than this on average (m/s)
    rest_speed: float = 0.02
    #: pinch: at most this many cloth vertices, within this many grid spacings (rest shape) of the anchor
    pinch_vertices: int = 9
    pinch_radius: float = 1.5
    #: a grasp finds cloth if a vertex lies within this horizontal radius (m) of the gripper ...
    grasp_radius: float = 0.03
    #: ... and no lower than this below the commanded grasp height (m)
    grasp_depth_tolerance: float = 0.04
    #: equality softness of the pinch (MuJoCo solref time constant, s; at least 2 dt)
    pinch_solref: float = 0.04
    #: ... and its impedance (MuJoCo solimp d0, d_width, width): near 1 holds the pinched cloth close to
    #: the fingers under load, as real fingers do (MuJoCo's default 0.9 0.95 let it lag 12 cm; docs/comparison.md)
    pinch_solimp: tuple[float, float, float] = (0.99, 0.999, 0.001)
    #: sliding friction of the bottom sheet (MuJoCo takes the larger of two touching geoms' values, so
    #: cloth on sheet slides with max(this, the blanket's friction), cloth on cloth with the blanket's own)
    sheet_friction: float = 0.5
    #: the mattress's top edges are rounded with this radius (m), like a real mattress's
    mattress_edge_radius: float = 0.02
    #: collision radius (half thickness) of the cloth, m
    cloth_radius: float = 0.004
    #: the fixed top-down coverage camera: height above the bed top (m) and vertical field of view (deg)
    top_camera_height: float = 2.6
    top_camera_fovy: float = 19.0
    #: how the blanket's head end is held: ``row`` pins its whole head row just behind the bed's head edge (as
    #: if tucked under the mattress), ``corners`` only the row's two end vertices (two tucked corners)
    head_pin: str = "row"

    def __post_init__(self) -> None:
        if self.head_pin not in HEAD_PINS:
            raise ConfigError(f"physics head_pin must be one of {', '.join(HEAD_PINS)}, got {self.head_pin!r}")


@dataclass(frozen=True)
class GraspModel:
    """How grasps fail.  Probabilities are per grasp; forces in newtons.

    Defaults are set to be realistic for a parallel-jaw gripper pinching a
    blanket from above (the HSR's own rate was not published; the authors'
    code re-grasped after misses detected by image similarity).
    """

    #: chance that the fingers close on cloth but fail to hold it
    miss_prob: float = 0.04
    #: chance that the cloth slips out at a random moment of the pull
    slip_prob: float = 0.06
    #: the pinch slips when the pull force exceeds this (friction limit of the fingers)
    max_hold_force: float = 12.0
    #: like the HSR, stop pulling early when the force exceeds this (blanket taut) ...
    stop_force: float = 9.0
    #: ... lift height above the grasp point during the pull (m) and pull speed (m/s)
    lift_height: float = 0.07
    pull_speed: float = 0.45
    enabled: bool = True
