"""A scripted, physics-free :class:`~bedtask.manipulator.Manipulator` for unit tests.

:class:`StubDriver` (registered as ``"stub"``) lets behaviour-tree nodes, the
task runner and strategies be tested in milliseconds and without MuJoCo:

* **Scripted grasp outcomes.**  Each accepted :meth:`StubDriver.start_grasp_pull`
  draws the next entry of ``outcomes``; the script is consumed in order and its
  last entry then repeats (``["miss", "success"]`` misses once, then always
  succeeds).  Outcomes and the poll on which each one ends the action (with
  ``n = grasp_polls``)::

      outcome       ends on poll   raises               robot time charged
      success       n + 1          -- (GraspResult)     full grasp time
      unreachable   1              TargetUnreachable    none
      miss          2              GraspMissed          1/n of it
      fault         max(1, n//2)+1 DriverFault          max(1, n//2)/n of it
      slip          max(1, n-1)+1  GraspSlipped         max(1, n-1)/n of it

  That is, a successful grasp-pull reports ``RUNNING`` on its first ``n``
  polls and ``SUCCEEDED`` on the next one; a move reports ``RUNNING`` on its
  first ``move_polls`` polls.

  An entry may also be a mapping, ``{outcome: success, gain: 0.2}`` (the
  coverage rises by ``gain``), ``{outcome: success, coverage: 0.95}`` (the
  coverage becomes 0.95) or ``{outcome: slip, polls: 6}`` (this grasp-pull's
  own ``n``); the outcome ``timeout`` runs until the action's time limit
  (``action_timeout`` robot seconds) and then fails with
  :class:`~bedtask.errors.DriverTimeout`.

* **Scripted moves and views.**  ``moves`` scripts the moves the same way
  (``ok``, ``timeout``, ``fault``, ``unreachable``, or ``{outcome: ok, polls: 5}``;
  default ``["ok"]``); ``observations`` scripts the head camera's frames
  (``synthetic``, the default; ``fault``, a dead camera; ``garbage``, a frame
  whose depth is NaN and of the wrong size; ``{corner: hidden}``, the synthetic
  frame with the blanket's corner reported hidden; or ``{rgb: a.png, depth:
  b.png}``, a saved image pair, depth a 16-bit millimetre PNG as in a collected
  dataset, whose corner the stub does not know: ``corner_uv`` is NaN).  Each
  script is consumed in order and its last entry repeats; a move to the side
  the robot already stands at draws no entry.

* **Scripted coverage.**  ``coverage[k]`` is the fraction of the bed top the
  blanket covers after ``k`` successful grasps (the last value repeats), unless
  a successful grasp's entry sets ``gain`` or ``coverage``.  The default starts
  at 0.6 and rises by 0.1 per success up to 1.0.

* **Synthetic but consistent RGB-D.**  :meth:`StubDriver.observe` ray-casts,
  per pixel and analytically, a scene of the floor (``z = 0``, grey), the bed
  as a box (top ``z = bed.height``, dark blue sheet) and the blanket as a
  1 cm slab on the bed top covering ``x`` from the head (``-L/2``) to
  ``-L/2 + coverage * L`` (white).  Depth is the optical-axis distance
  (float32 metres), so :meth:`~bedtask.manipulator.Manipulator.deproject`
  round-trips exactly.  ``obs.info`` carries ``coverage``, ``corner_uv`` (the
  pixel, possibly outside the image, of the blanket's free corner on the
  robot's side) and ``corner_xyz`` (that corner in the bed frame).

* **Recorded calls.**  :attr:`StubDriver.calls` lists every public call as a
  tuple -- ``("reset", seed, side)``, ``("move", side)``, ``("observe",)``,
  ``("observe_top",)``, ``("grasp_pull", pick, target)`` (accepted calls only,
  points as float tuples), ``("cancel", action_name)``, ``("release",)`` --
  and ``reset`` clears it.  The same scripts always give the same calls.

Robot times default to the HSR's means in the paper's Table 1: 32 s to move
to a side, 18 s per grasp execution.
"""

from .driver import StubDriver
from .scene import (
    BED_SIDE_RGB,
    BLANKET_RGB,
    BLANKET_THICKNESS,
    CAMERA_FOVY_DEG,
    FLOOR_RGB,
    HEAD_CAMERA_BACK,
    HEAD_CAMERA_HEIGHT,
    SHEET_RGB,
    TOP_CAMERA_ABOVE,
    render_scene,
)
from .script import (
    DEFAULT_ACTION_TIMEOUT,
    DEFAULT_ROBOT_TIMES,
    MOVE_OUTCOMES,
    OUTCOMES,
    VIEWS,
    GraspStep,
    MoveStep,
    ViewStep,
    grasp_step,
    move_step,
    view_step,
)

__all__ = [
    "BED_SIDE_RGB", "BLANKET_RGB", "BLANKET_THICKNESS", "CAMERA_FOVY_DEG", "DEFAULT_ACTION_TIMEOUT",
    "DEFAULT_ROBOT_TIMES", "FLOOR_RGB", "HEAD_CAMERA_BACK", "HEAD_CAMERA_HEIGHT", "MOVE_OUTCOMES", "OUTCOMES",
    "SHEET_RGB", "TOP_CAMERA_ABOVE", "VIEWS", "GraspStep", "MoveStep", "StubDriver", "ViewStep", "grasp_step",
    "move_step", "render_scene", "view_step",
]
