"""Where Debian installs ROS 1's Python modules, and putting them on ``sys.path`` (after the venv's).

Both :mod:`~bedtask_drivers.ros.rosenv` (making ROS importable) and :mod:`~bedtask_drivers.ros.genmsgs`
(generating the message packages, which needs Debian's genpy) start here.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

#: where Debian 12 installs ROS 1's Python modules (apt: python3-rospy, python3-*-msgs, ...)
SYSTEM_DIST = "/usr/lib/python3/dist-packages"


def add_system_path() -> None:
    """Append Debian's dist-packages to ``sys.path`` (last, so the venv's numpy etc. keep priority), if rospy is
    not importable already (a sourced ROS workspace wins)."""
    if importlib.util.find_spec("rospy") is None and SYSTEM_DIST not in sys.path:
        sys.path.append(SYSTEM_DIST)
        importlib.invalidate_caches()
