"""What every node of the task shares: the ``/bed`` blackboard namespace, the rollout's latched fault, and the
set-up of a node's declared ports, driver and images (:class:`BlackboardNode`, the base of
:class:`BedBehaviour` and of the :class:`~bedtask.behaviours.record.RecordAttempt` decorator)."""

from __future__ import annotations

from typing import Any

import numpy as np
import py_trees
from py_trees.common import Access, Status

from ..errors import ConfigError, DriverError, DriverFault
from ..manipulator import Manipulator
from ..media import ImageSink
from ..nodespec import Param
from ..types import Observation

#: The blackboard namespace of the task.
NAMESPACE = "/bed"


#: Where the first :class:`~bedtask.errors.DriverFault` of a rollout is latched.
FAULT_KEY = f"{NAMESPACE}/fault"


def fault_record(exc: BaseException, node: str | None, during: str = "tree") -> dict:
    """The one-line record of a fault: ``{type, reason, message, node, during}`` (``during``: ``tree`` or
    ``reset``)."""
    message = " ".join(str(exc).split()) or type(exc).__name__
    return {"type": type(exc).__name__, "reason": getattr(exc, "reason", "driver_fault"), "message": message,
            "node": node, "during": during}


def latch_fault(exc: BaseException, node: str | None, during: str = "tree") -> dict:
    """Latch ``exc`` as the rollout's fault at ``/bed/fault`` unless one is latched already; the latched one."""
    storage = py_trees.blackboard.Blackboard.storage
    if storage.get(FAULT_KEY) is None:
        storage[FAULT_KEY] = fault_record(exc, node, during)
    return storage[FAULT_KEY]


def latched_fault() -> dict | None:
    """The rollout's latched fault (:func:`latch_fault`), or ``None``."""
    return py_trees.blackboard.Blackboard.storage.get(FAULT_KEY)


def jsonable(x: Any) -> Any:
    """``x`` with numpy arrays and scalars as plain lists and numbers, floats rounded to 6 places (for the
    records the behaviours write)."""
    if isinstance(x, np.ndarray):
        return [jsonable(v) for v in x.tolist()]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float):
        return round(x, 6)
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    return x


def check_camera(part: Any, driver: Manipulator) -> None:
    """Let a strategy or checker that reads images of one size (the learned ones) refuse the driver's camera
    at setup, before the robot moves (``check_camera``; a ``ConfigError`` naming the sizes)."""
    check = getattr(part, "check_camera", None)
    if callable(check):
        check(driver)


_MISSING = object()


class BlackboardNode:
    """The set-up a task node shares, a leaf behaviour or a decorator: its declared blackboard ports on a
    client of its own, and the resources injected at ``setup``.

    Mixed in before a py_trees class (``class X(BlackboardNode, py_trees.behaviour.Behaviour)``), whose
    ``__init__`` runs first; then :meth:`attach_ports`.  ``keys`` maps port names to blackboard keys,
    overriding the defaults in ``READS``/``WRITES`` (and ``COMMON_WRITES``, the ports every node of a kind
    writes).
    """

    PARAMS: dict[str, Param] = {}
    READS: dict[str, str] = {}
    WRITES: dict[str, str] = {}
    COMMON_WRITES: dict[str, str] = {}

    def attach_ports(self, keys: dict[str, str] | None) -> None:
        """Resolve the ports (:meth:`resolve_keys`), register their keys on a blackboard client named after
        the node (write ports for writing), and leave the driver and images to :meth:`setup`."""
        self.keys = self.resolve_keys(keys)
        self.blackboard = self.attach_blackboard_client(name=self.name)
        writes = self.all_writes()
        for port, key in self.keys.items():
            self.blackboard.register_key(key=key, access=Access.WRITE if port in writes else Access.READ)
        self.driver: Manipulator | None = None
        self.images: ImageSink | None = None

    @classmethod
    def all_writes(cls) -> dict[str, str]:
        """The write ports, including the common ones."""
        return {**cls.WRITES, **cls.COMMON_WRITES}

    @classmethod
    def resolve_keys(cls, keys: dict[str, str] | None) -> dict[str, str]:
        """Port -> key after applying ``keys``; raises ``ConfigError`` for an unknown port."""
        ports = {**cls.READS, **cls.all_writes()}
        for port in keys or {}:
            if port not in ports:
                raise ConfigError(f"{cls.__name__} has no blackboard port {port!r} "
                                  f"(ports: {', '.join(sorted(ports)) or 'none'})")
        return {**ports, **(keys or {})}

    # -- setup: resources are injected here ----------------------------------
    def setup(self, **kwargs: Any) -> None:
        """Take the ``driver`` (required) and ``images`` (optional) resources from ``kwargs``."""
        driver = kwargs.get("driver")
        if not isinstance(driver, Manipulator):
            raise ConfigError(f"{self.name}: setup() needs driver=<a Manipulator>, got {type(driver).__name__}")
        self.driver = driver
        self.images = kwargs.get("images")

    # -- blackboard helpers -----------------------------------------------------
    def read(self, port: str, default: Any = _MISSING) -> Any:
        """The value at ``port``'s key; ``default`` if it is not on the blackboard (else ``KeyError``)."""
        key = self.keys[port]
        if not self.blackboard.exists(key):
            if default is _MISSING:
                raise KeyError(f"{self.name}: blackboard key {key} (port {port!r}) has not been written")
            return default
        return self.blackboard.get(key)

    def write(self, port: str, value: Any) -> None:
        """Set ``port``'s key to ``value``."""
        self.blackboard.set(self.keys[port], value)


class BedBehaviour(BlackboardNode, py_trees.behaviour.Behaviour):
    """Base of the task's behaviours: declared ports on a blackboard client, the injected driver,
    and :meth:`fail` to end with a recorded reason.

    ``keys`` maps port names to blackboard keys, overriding the defaults in
    ``READS``/``WRITES``; every behaviour also writes the ``failure`` port.
    """

    #: every behaviour may record why it failed
    COMMON_WRITES = {"failure": f"{NAMESPACE}/failure"}

    def __init__(self, name: str, keys: dict[str, str] | None = None) -> None:
        super().__init__(name=name)
        self.attach_ports(keys)

    def fail(self, reason: str, detail: str = "") -> Status:
        """Record ``/bed/failure`` = ``{node, reason, detail}`` and return ``FAILURE``."""
        self.write("failure", {"node": self.name, "reason": reason, "detail": detail})
        self.feedback_message = f"{reason}: {detail}" if detail else reason
        return Status.FAILURE

    def fault(self, exc: DriverFault) -> Status:
        """Latch ``exc`` as the rollout's fault (:func:`latch_fault`), record it as the failure, fail."""
        latch_fault(exc, self.name)
        return self.fail(exc.reason, " ".join(str(exc).split()))

    def observe(self) -> Observation | Status:
        """The head camera's observation, validated; or, when there is none, the status to end with: a fault
        latched (:meth:`fault`), the driver's failure reason, or ``driver_fault`` for a malformed observation
        (a camera that returns garbage)."""
        try:
            obs = self.driver.observe()
            obs.validate()
        except DriverFault as exc:
            return self.fault(exc)
        except DriverError as exc:
            return self.fail(exc.reason, str(exc))
        except (ValueError, AttributeError) as exc:
            return self.fail("driver_fault", f"malformed observation: {exc}")
        return obs

    def held(self) -> bool:
        """Whether the rollout has faulted: then the behaviour touches the robot no more (see :meth:`halt`)."""
        return latched_fault() is not None

    def halt(self) -> Status:
        """Fail at once, recording nothing, because the robot faulted (no goal sent, no sensor read)."""
        self.feedback_message = "not run: the robot faulted"
        return Status.FAILURE
