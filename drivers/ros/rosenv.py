"""Make ROS 1 importable from the project's venv: Debian's rospy, actionlib, tf2_ros and message packages, and the
message packages generated from drivers/ros/msg/ (control_msgs, tmc_control_msgs, bedtask_msgs).

Importing this module imports no ROS; :func:`require_ros` does the work, once, and fails with one line naming
what is missing and the fix.
"""

from __future__ import annotations

import importlib
import importlib.util
import shutil
import sys

from bedtask.errors import ConfigError

from .systempath import add_system_path

#: the fix printed by every error here
SETUP_HINT = "bash scripts/setup.sh --ros"
#: the Python modules the ROS drivers and the bridge use, from Debian's packages
SYSTEM_MODULES = ("rospy", "actionlib", "tf2_ros", "genpy", "genmsg", "std_msgs", "actionlib_msgs", "geometry_msgs",
                  "sensor_msgs", "trajectory_msgs", "nav_msgs", "move_base_msgs", "tf2_msgs")

_ready = False


def missing() -> list[str]:
    """The ROS pieces not installed here: module names from SYSTEM_MODULES, and 'roscore' if it is not on PATH."""
    add_system_path()
    gone = [m for m in SYSTEM_MODULES if importlib.util.find_spec(m) is None]
    return gone + ([] if shutil.which("roscore") else ["roscore"])


def require_ros(what: str = "the ROS drivers") -> None:
    """Make rospy, actionlib, tf2_ros and every message package importable, or raise a one-line ConfigError.

    Generates the control_msgs / tmc_control_msgs / bedtask_msgs packages (bedtask_drivers.ros.genmsgs) into
    the venv when
    they are missing or older than their definitions.  Cheap after the first call.
    """
    global _ready
    if _ready:
        return
    gone = [m for m in missing() if m != "roscore"]
    if gone:  # without rospy nothing of ROS is there: name just it
        names = "rospy" if "rospy" in gone else ", ".join(gone)
        raise ConfigError(f"{what} needs ROS 1 ({names}), which is not installed: {SETUP_HINT}")
    from bedtask_drivers.ros import genmsgs

    out = genmsgs.default_out()
    if not genmsgs.is_current(out):
        try:
            genmsgs.generate(out)
        except Exception as exc:  # noqa: BLE001 - any failure here is reported as one line with its fix
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise ConfigError(f"{what} needs the ROS messages {', '.join(genmsgs.PACKAGES)}, which could not be "
                              f"generated in {out} ({type(exc).__name__}: {first}): {SETUP_HINT}") from exc
        importlib.invalidate_caches()
    if str(out) not in sys.path:
        sys.path.append(str(out))
    _import_all(what, [*SYSTEM_MODULES, *genmsgs.PACKAGES])
    _ready = True


def _import_all(what: str, modules: list[str]) -> None:
    """Import each of ``modules``, or raise a one-line ConfigError naming the first that does not import and why
    (a module that is present but broken: a Debian package whose own dependency is missing)."""
    for name in modules:
        try:
            importlib.import_module(name)
        except Exception as exc:  # noqa: BLE001 - an ImportError, or any error raised while the module runs
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ConfigError(f"{what} needs ROS 1, but its module {name} does not import ({first}): "
                              f"{SETUP_HINT}") from None
