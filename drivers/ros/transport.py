"""ROS 1 plumbing for the drivers: one node, action clients, latest-message caches and tf, every wait bounded.

Everything here waits on the **wall clock** and raises a
:class:`~bedtask.errors.DriverFault` naming the topic, action or frame that
stayed silent: under ``/use_sim_time`` ROS time stops when the simulator does,
and a driver must never hang on it.  ROS time (``rospy.get_time()``) is used
for stamps and robot time only.
"""

from __future__ import annotations

import collections
import logging
import socket
import threading
import time
import urllib.parse
from collections.abc import Callable

import numpy as np

from bedtask.errors import DriverFault, DriverTimeout

from .rosenv import require_ros


def wait_until(cond: Callable[[], object], timeout: float, what: str, transport: Transport | None = None,
               period: float = 0.005):
    """Poll ``cond`` every ``period`` s until it returns something truthy (returned); past ``timeout`` wall seconds
    a :class:`DriverTimeout` saying ``what`` did not happen.  With ``transport``, its master is checked once a
    second meanwhile (a lost master is a :class:`DriverFault` at once)."""
    deadline = time.monotonic() + timeout
    next_master_check = time.monotonic() + 1.0
    while True:
        value = cond()
        if value:
            return value
        now = time.monotonic()
        if now >= deadline:
            raise DriverTimeout(f"{what} within {timeout:g} s")
        if transport is not None and now >= next_master_check:
            transport.check_master()
            next_master_check = now + 1.0
        time.sleep(period)


class Latest:
    """The last few messages of one topic, with their ROS stamps (``header.stamp``, or receipt time)."""

    def __init__(self, rospy, topic: str, msg_type, keep: int = 4) -> None:
        self.topic = topic
        self._rospy = rospy
        self._lock = threading.Lock()
        self._msgs: collections.deque = collections.deque(maxlen=keep)
        #: how many messages have arrived (to wait for one that arrives after some event)
        self.count = 0
        self.sub = rospy.Subscriber(topic, msg_type, self._cb, queue_size=keep, buff_size=1 << 24, tcp_nodelay=True)

    def _cb(self, msg) -> None:
        header = getattr(msg, "header", None)
        stamp = header.stamp.to_sec() if header is not None else self._rospy.get_time()
        with self._lock:
            self._msgs.append((stamp, msg))
            self.count += 1

    def messages(self) -> list[tuple[float, object]]:
        """``[(stamp, message)]``, oldest first."""
        with self._lock:
            return list(self._msgs)

    def latest(self, newer_than: float | None = None):
        """The newest message stamped at or after ``newer_than``, or ``None``."""
        msgs = self.messages()
        if not msgs:
            return None
        stamp, msg = msgs[-1]
        return msg if newer_than is None or stamp >= newer_than - 1e-9 else None

    def close(self) -> None:
        self.sub.unregister()


class Transport:
    """One ROS node for a driver: the master, action clients, topic caches and a tf buffer."""

    def __init__(self, what: str, node_name: str = "bedtask", connect_timeout: float = 10.0) -> None:
        require_ros(what)
        import actionlib  # noqa: F401 - imported here so that bedtask_drivers.ros imports without ROS
        import rosgraph
        import rospy
        import tf2_ros

        self.rospy, self.tf2_ros = rospy, tf2_ros
        self.what = what
        self.master_uri = rosgraph.get_master_uri()
        self.connect_timeout = connect_timeout
        self.check_master(timeout=connect_timeout)
        _quiet_actionlib()
        if not rospy.core.is_initialized():
            # signals are ours: Ctrl-C reaches the run, which cancels the goals before exiting
            rospy.init_node(node_name, anonymous=True, disable_signals=True, disable_rosout=False)
        self.tf = tf2_ros.Buffer(cache_time=rospy.Duration(60.0))
        self._tf_listener = tf2_ros.TransformListener(self.tf)
        self._latest: dict[str, Latest] = {}

    # -- the master ---------------------------------------------------------
    def check_master(self, timeout: float = 1.0) -> None:
        """A :class:`DriverFault` if the ROS master does not accept a connection within ``timeout``."""
        url = urllib.parse.urlparse(self.master_uri)
        deadline = time.monotonic() + timeout
        while True:
            try:
                with socket.create_connection((url.hostname, url.port or 11311), timeout=max(0.1, timeout)):
                    return
            except OSError as exc:
                if time.monotonic() >= deadline:
                    raise DriverFault(f"{self.what}: the ROS master at {self.master_uri} does not answer ({exc}); "
                                      "is roscore running and ROS_MASTER_URI right?") from None
                time.sleep(0.1)

    def now(self) -> float:
        """ROS time (s): the simulator's clock under ``/use_sim_time``, else the wall clock."""
        return self.rospy.get_time()

    def param(self, name: str, default=None):
        """A parameter from the parameter server, or ``default``."""
        try:
            return self.rospy.get_param(name, default)
        except Exception:  # noqa: BLE001 - a master that went away answers nothing
            return default

    # -- topics ---------------------------------------------------------------
    def latest(self, topic: str, msg_type, keep: int = 4) -> Latest:
        """The (shared) cache of ``topic``, subscribed on first use."""
        cache = self._latest.get(topic)
        if cache is None:
            self.check_master()  # subscribing registers with the master, which rospy retries for ever
            cache = self._latest[topic] = Latest(self.rospy, topic, msg_type, keep)
        return cache

    def wait_message(self, topic: str, msg_type, newer_than: float | None, timeout: float, keep: int = 4):
        """The newest message on ``topic`` stamped at or after ``newer_than`` (ROS time), waiting at most
        ``timeout`` wall seconds; a :class:`DriverTimeout` naming the topic otherwise."""
        cache = self.latest(topic, msg_type, keep)
        age = "" if newer_than is None else " newer than the robot's last motion"
        return wait_until(lambda: cache.latest(newer_than), timeout, f"no message on {topic}{age}", self)

    def publisher(self, topic: str, msg_type, latch: bool = False):
        return self.rospy.Publisher(topic, msg_type, queue_size=4, latch=latch)

    # -- actions ----------------------------------------------------------------
    def action_client(self, name: str, action_type, timeout: float | None = None):
        """A connected ``SimpleActionClient``; a :class:`DriverTimeout` if no server answers in ``timeout``."""
        import actionlib

        client = actionlib.SimpleActionClient(name, action_type)
        wait_until(lambda: _server_ready(client.action_client), timeout or self.connect_timeout,
              f"no action server {name} answered", self)
        return client

    def service(self, name: str, srv_type, timeout: float):
        """A service proxy; a :class:`DriverTimeout` if the service does not appear in ``timeout``."""
        import rosservice

        def available():
            try:
                return name in rosservice.get_service_list()
            except Exception:  # noqa: BLE001
                return False

        wait_until(available, timeout, f"no service {name} appeared", self, period=0.05)
        return self.rospy.ServiceProxy(name, srv_type)

    # -- tf -----------------------------------------------------------------------
    def transform(self, target: str, source: str, stamp: float | None, timeout: float) -> np.ndarray:
        """The 4x4 pose of frame ``source`` in frame ``target`` at ROS time ``stamp`` (``None``: the latest),
        waiting at most ``timeout`` wall seconds; a :class:`DriverTimeout` naming both frames otherwise."""
        rospy = self.rospy
        t = rospy.Time(0) if stamp is None else rospy.Time.from_sec(stamp)
        zero = rospy.Duration(0)

        def ready():
            try:
                return self.tf.can_transform(target, source, t, zero)
            except Exception:  # noqa: BLE001
                return False

        when = "latest" if stamp is None else f"at {stamp:.3f}"
        wait_until(ready, timeout, f"no tf {target} -> {source} ({when})", self)
        tr = self.tf.lookup_transform(target, source, t, zero).transform
        return pose_matrix((tr.translation.x, tr.translation.y, tr.translation.z),
                           (tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w))

    def close(self) -> None:
        for cache in self._latest.values():
            cache.close()
        self._latest.clear()


class _Benign(logging.Filter):
    """actionlib's complaints about a goal the client has stopped tracking: they follow from replacing a running
    goal with a new one (a pull stopped early) or cancelling one as it ends, and are not errors."""

    NOISE = ("Got a transition callback on a goal handle that we're not tracking",
             "Received comm state PREEMPTING when in simple state DONE",
             "Received comm state RECALLING when in simple state DONE")

    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.getMessage()
        return not any(n in msg for n in self.NOISE)


def _quiet_actionlib() -> None:
    for name in ("rosout", "rospy"):
        logger = logging.getLogger(name)
        if not any(isinstance(f, _Benign) for f in logger.filters):
            logger.addFilter(_Benign())
    for handler in logging.getLogger("rosout").handlers:
        if not any(isinstance(f, _Benign) for f in handler.filters):
            handler.addFilter(_Benign())


def _server_ready(ac) -> bool:
    """Whether an ``actionlib.ActionClient`` is connected to its server (what ``wait_for_server`` checks,
    without its wait, which runs on ROS time)."""
    status = ac.last_status_msg
    if not status:
        return False
    server = status._connection_header["callerid"]
    if not (ac.pub_goal.impl.has_connection(server) and ac.pub_cancel.impl.has_connection(server)):
        return False
    return (any(c.callerid_pub == server for c in ac.result_sub.impl.connections)
            and any(c.callerid_pub == server for c in ac.feedback_sub.impl.connections))


# ------------------------------------------------------------------------------------- small geometry helpers
def quat_matrix(q) -> np.ndarray:
    """Rotation matrix of a quaternion ``(x, y, z, w)`` (ROS order)."""
    import pinocchio as pin

    q = np.asarray(q, float)
    return pin.Quaternion(q / np.linalg.norm(q)).toRotationMatrix()


def matrix_quat(r: np.ndarray) -> tuple[float, float, float, float]:
    """Quaternion ``(x, y, z, w)`` (ROS order) of a rotation matrix."""
    import pinocchio as pin

    return tuple(float(c) for c in pin.Quaternion(np.asarray(r, float)).coeffs())


def pose_matrix(translation, quaternion) -> np.ndarray:
    """4x4 homogeneous transform from a translation and a quaternion ``(x, y, z, w)``."""
    m = np.eye(4)
    m[:3, :3] = quat_matrix(quaternion)
    m[:3, 3] = translation
    return m


def planar(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    """4x4 transform of a planar pose."""
    c, s = np.cos(yaw), np.sin(yaw)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = (x, y, z)
    return m
