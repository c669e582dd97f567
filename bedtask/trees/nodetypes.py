"""Node types usable from YAML and their registry: :class:`NodeType`, :data:`NODE_TYPES`, the built-ins.

A node type says what a YAML node of that ``type`` may hold (its declared parameters, blackboard ports and
kind: behaviour, composite, decorator or the ``Subtree`` include) and how to build its py_trees node.  The
task's behaviours and its ``RecordAttempt`` decorator are registered by name with lazy
``"module:Class"`` entries, as the strategies are, and loaded the way another package's are (the
``bedtask.nodes`` entry-point group: a :class:`NodeType`, or a class following the
:class:`~bedtask.behaviours.BedBehaviour` conventions, :func:`node_type_of`); a task file's ``type:`` may
name one as ``package.module:Name``.  py_trees' composites, decorators and placeholders are registered here
with the parameters their YAML form takes.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import py_trees

from ..behaviours import BedBehaviour, BlackboardNode
from ..nodespec import Param, at_least, declarations, params_problem, what_is
from ..registry import Registry


@dataclass
class NodeType:
    """A node type usable from YAML.

    ``kind`` is ``"behaviour"`` (no children), ``"composite"`` (one or more) or
    ``"decorator"`` (exactly one).  ``build(name, params, keys, children)``
    makes the py_trees node.  ``reads``/``writes`` are the blackboard ports
    (port -> default key) used to check the wiring; ``clears`` are write ports
    that only reset a key (they do not count as writers).  ``constructor`` is
    the callable whose keyword arguments the parameters are (a class, or a
    function for py_trees' nodes), when there is one: its defaults are the
    declared ones (``tests/test_params.py``).
    """

    name: str
    kind: str
    build: Callable[..., py_trees.behaviour.Behaviour]
    params: dict[str, Param] = field(default_factory=dict)
    reads: dict[str, str] = field(default_factory=dict)
    writes: dict[str, str] = field(default_factory=dict)
    clears: tuple[str, ...] = ()
    doc: str = ""
    constructor: Callable | None = None

    @property
    def ports(self) -> dict[str, str]:
        """All blackboard ports, port -> default key."""
        return {**self.reads, **self.writes}

    def summary(self) -> str:
        """The first line of the documentation."""
        return (self.doc.strip().splitlines() or [""])[0]


def _is_task_decorator(cls: type) -> bool:
    """Whether ``cls`` is a py_trees decorator with the task's node set-up (ports, driver: as
    :class:`~bedtask.behaviours.RecordAttempt`)."""
    return issubclass(cls, BlackboardNode) and issubclass(cls, py_trees.decorators.Decorator)


def _node_problem(obj) -> str | None:
    """Why a loaded plug-in is not a node type: neither a :class:`NodeType` nor a behaviour class, or bad
    ``PARAMS``, ``READS`` or ``WRITES``."""
    if isinstance(obj, NodeType):
        if obj.kind not in ("behaviour", "composite", "decorator"):
            return f"has kind {obj.kind!r}, not behaviour, composite or decorator"
        return params_problem(obj.params, obj.constructor)
    if not (isinstance(obj, type) and (issubclass(obj, BedBehaviour) or _is_task_decorator(obj))):
        return f"is {what_is(obj)}, not a NodeType or a bedtask.behaviours.BedBehaviour subclass"
    for ports in ("READS", "WRITES"):
        value = getattr(obj, ports)
        if not isinstance(value, dict) or not all(isinstance(k, str) and Param("key").problem(v) is None
                                                  for k, v in value.items()):
            return f"declares {ports} that are not a mapping of port names to blackboard keys ('/...')"
    return params_problem(obj.PARAMS, obj)


def node_type_of(name: str, obj) -> NodeType:
    """The node type ``name`` for a loaded plug-in ``obj`` (checked by :func:`_node_problem`): a
    :class:`NodeType` (renamed to ``name``) or a behaviour class (:func:`behaviour_type`)."""
    if isinstance(obj, NodeType):
        return obj if obj.name == name else replace(obj, name=name)
    return behaviour_type(obj, name)


#: Node types by name: the built-ins, the ``bedtask.nodes`` entry points, any registered from code with
#: :func:`register_behaviour` / :func:`register_node_type`; ``package.module:Name`` names one too.
NODE_TYPES = Registry("node type", group="bedtask.nodes", check=_node_problem, adapt=node_type_of)

#: Keys every node accepts besides its parameters.
RESERVED = ("type", "name", "children", "child", "blackboard", "doc")


def register_node_type(node_type: NodeType) -> NodeType:
    """Add ``node_type`` to :data:`NODE_TYPES` (error if the name is taken by another)."""
    NODE_TYPES.register(node_type.name, node_type)
    return node_type


def _doc(cls: type) -> str:
    return inspect.getdoc(cls) or ""


def behaviour_type(cls: type, name: str | None = None) -> NodeType:
    """The node type of a class that follows the :class:`~bedtask.behaviours.BedBehaviour` conventions:
    ``cls(name=..., keys=..., **params)`` with ``PARAMS``/``READS``/``WRITES`` declared; a task decorator
    (:class:`~bedtask.behaviours.RecordAttempt`) takes its ``child=`` too, and ``CLEARS`` its write ports that
    only reset a key."""
    decl = declarations(cls)
    writes = {**decl.writes, **getattr(cls, "COMMON_WRITES", {})}
    if _is_task_decorator(cls):
        def build(name, params, keys, children):
            return cls(name=name, child=children[0], keys=keys or None, **params)

        return NodeType(name or cls.__name__, "decorator", build, decl.params, decl.reads, writes,
                        clears=tuple(getattr(cls, "CLEARS", ())), doc=_doc(cls), constructor=cls)

    def build(name, params, keys, children):
        return cls(name=name, keys=keys or None, **params)

    return NodeType(name or cls.__name__, "behaviour", build, decl.params, decl.reads, writes, doc=_doc(cls),
                    constructor=cls)


def register_behaviour(cls: type, name: str | None = None) -> NodeType:
    """Register a leaf behaviour class (:func:`behaviour_type`) in :data:`NODE_TYPES`."""
    return register_node_type(behaviour_type(cls, name))


# --------------------------------------------------------------------------- py_trees' nodes, as YAML takes them


def sequence(name: str, children: list, memory: bool = True) -> py_trees.composites.Sequence:
    """py_trees' Sequence, remembering the running child by default."""
    return py_trees.composites.Sequence(name=name, memory=memory, children=children)


def selector(name: str, children: list, memory: bool = False) -> py_trees.composites.Selector:
    """py_trees' Selector, re-checking higher priorities by default."""
    return py_trees.composites.Selector(name=name, memory=memory, children=children)


def parallel(name: str, children: list, policy: str = "success_on_all",
             synchronise: bool = True) -> py_trees.composites.Parallel:
    """py_trees' Parallel with its policy given by name."""
    pol = (py_trees.common.ParallelPolicy.SuccessOnAll(synchronise=synchronise) if policy == "success_on_all"
           else py_trees.common.ParallelPolicy.SuccessOnOne())
    return py_trees.composites.Parallel(name=name, policy=pol, children=children)


def retry(name: str, child, num_failures: int) -> py_trees.decorators.Retry:
    """py_trees' Retry."""
    return py_trees.decorators.Retry(name=name, child=child, num_failures=num_failures)


def repeat(name: str, child, num_success: int) -> py_trees.decorators.Repeat:
    """py_trees' Repeat."""
    return py_trees.decorators.Repeat(name=name, child=child, num_success=num_success)


def _composite(constructor: Callable) -> Callable:
    def build(name, params, keys, children):
        return constructor(name, children, **params)
    return build


def _decorator(constructor: Callable) -> Callable:
    def build(name, params, keys, children):
        return constructor(name=name, child=children[0], **params)
    return build


def _register_composites() -> None:
    register_node_type(NodeType(
        "Sequence", "composite", _composite(sequence),
        {"memory": Param("bool", True, "resume at the running child (true) or restart from the first (false)")},
        doc="Run the children in order; FAILURE at the first that fails, SUCCESS when all succeed.",
        constructor=sequence))
    register_node_type(NodeType(
        "Selector", "composite", _composite(selector),
        {"memory": Param("bool", False, "resume at the running child (true) or re-check higher priorities (false)")},
        doc="Try the children in order; SUCCESS at the first that succeeds, FAILURE when all fail.",
        constructor=selector))
    register_node_type(NodeType(
        "Parallel", "composite", _composite(parallel),
        {"policy": Param("str", "success_on_all", "when the parallel succeeds",
                         choices=("success_on_all", "success_on_one")),
         "synchronise": Param("bool", True, "with success_on_all: do not re-tick children that succeeded")},
        doc="Tick all children every tick; FAILURE as soon as one fails, SUCCESS by its policy.",
        constructor=parallel))


def _register_decorators() -> None:
    register_node_type(NodeType(
        "Retry", "decorator", _decorator(retry),
        {"num_failures": Param("int", doc="give up (FAILURE) at this many failures of the child", check=at_least(1))},
        doc="Re-run the child after it fails; FAILURE at the num_failures-th failure, SUCCESS when it succeeds.",
        constructor=retry))
    register_node_type(NodeType(
        "Repeat", "decorator", _decorator(repeat),
        {"num_success": Param("int", doc="SUCCESS after this many successes of the child (-1: forever)")},
        doc="Re-run the child after it succeeds, num_success times; FAILURE when it fails.", constructor=repeat))
    for nm, cls, doc in (
        ("FailureIsSuccess", py_trees.decorators.FailureIsSuccess, "Turn the child's FAILURE into SUCCESS."),
        ("SuccessIsFailure", py_trees.decorators.SuccessIsFailure, "Turn the child's SUCCESS into FAILURE."),
        ("Inverter", py_trees.decorators.Inverter, "Swap the child's SUCCESS and FAILURE."),
    ):
        register_node_type(NodeType(nm, "decorator", _decorator(cls), {}, doc=doc, constructor=cls))


def _register_placeholders() -> None:
    for nm, cls, doc in (
        ("Success", py_trees.behaviours.Success, "Always SUCCESS (a placeholder)."),
        ("Failure", py_trees.behaviours.Failure, "Always FAILURE (a placeholder)."),
        ("Running", py_trees.behaviours.Running, "Always RUNNING (a placeholder)."),
    ):
        register_node_type(NodeType(nm, "behaviour", lambda name, params, keys, children, c=cls: c(name=name),
                                    {}, doc=doc, constructor=cls))
    register_node_type(NodeType(
        "Subtree", "subtree", lambda *a, **k: None,
        {"use": Param("str", None, "name of a sub-tree under 'subtrees:' (of this file, or of 'file')",
                      nullable=True),
         "file": Param("str", None, "another task file, relative to this one; without 'use', its 'tree:'",
                       nullable=True),
         "args": Param("mapping", None, "values for the sub-tree's ${arg} placeholders", nullable=True)},
        doc="Expand a named sub-tree (or another file's tree) here, filling its ${arg} placeholders."))


#: The task's own node types, by name: lazy ``module:Class`` entries, loaded (and checked) when first used.
TASK_NODES = {
    "MoveToSide": "bedtask.behaviours.move:MoveToSide",
    "Perceive": "bedtask.behaviours.move:Perceive",
    "SelectPickPoint": "bedtask.behaviours.select:SelectPickPoint",
    "GraspPull": "bedtask.behaviours.grasp:GraspPull",
    "CheckCoverage": "bedtask.behaviours.coverage:CheckCoverage",
    "MeasureCoverage": "bedtask.behaviours.coverage:MeasureCoverage",
    "RecordAttempt": "bedtask.behaviours.record:RecordAttempt",
}


def _register_builtins() -> None:
    """The task's node types first, then py_trees' nodes."""
    for name, path in TASK_NODES.items():
        NODE_TYPES.register(name, path)
    _register_composites()
    _register_decorators()
    _register_placeholders()


_register_builtins()
