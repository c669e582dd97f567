"""YAML -> validated py_trees tree: the node-type registry, the file format, file:line errors.

A task file declares a behaviour tree and, optionally, how to run it::

    version: 1
    run:                      # optional: defaults for `bedtask run` (CLI options override)
      driver: sim-hsr
      strategy: oracle
      rollouts: 3
    subtrees:                 # optional: named, parameterised sub-trees
      side:
        args: [side]
        tree: {type: MoveToSide, side: "${side}"}
    tree:                     # the root node
      type: Sequence
      children:
        - {type: Subtree, use: side, args: {side: bottom}}

Every node is a mapping with ``type`` (a registered node type, see
:data:`NODE_TYPES`), an optional ``name``, the type's parameters, an optional
``blackboard`` mapping (port -> key) that moves a port to another key, and its
children: ``children: [...]`` for a composite, ``child: {...}`` for a decorator
(none for a behaviour).  ``Subtree`` nodes are expanded in place: ``use`` names
a sub-tree of this file (or of ``file``, a path relative to this one), ``args``
fill its ``${arg}`` placeholders.  The full reference is ``docs/reference/yaml-format.md``.

Validation happens before anything is built and stops at the first problem,
reported as one :class:`TreeError` line ``file:line: message``: YAML syntax,
an unknown node type ("did you mean"), an unknown or missing parameter (with
the accepted ones), a value of the wrong type, a decorator without exactly one
child, a composite without children, a blackboard key that a node reads but no
node writes, an unknown run option.  Nothing is ever substituted silently.

Built trees get their resources at ``setup`` time (``BehaviourTree.setup(driver=...,

The package, one concept a module:

==================  =====================================================================================
``errors``          :class:`TreeError` and the wording its messages share
``yamlfile``        YAML with line numbers (:class:`YMap`, :class:`YList`, :func:`load_yaml`), its limits
``nodetypes``       :class:`NodeType`, :data:`NODE_TYPES`, :func:`register_behaviour`, the built-ins
``treenode``        :class:`TreeNode`, the validated tree, and :func:`check_wiring`
``placeholders``    sub-trees' ``${arg}`` placeholders and declared arguments (:func:`subtree_parts`)
``parser``          YAML documents -> :class:`TreeNode` trees, sub-trees expanded
``runspec``         the ``run:`` section (:class:`RunSpec`, :data:`RUN_FIELDS`, :func:`parse_run`)
``taskfile``        :class:`TaskFile`, :func:`load`, :func:`validate`
``display``         :func:`to_dot`, :func:`ascii_or_unicode_tree`, the node-type tables
==================  =====================================================================================
"""

from __future__ import annotations

from .display import ascii_or_unicode_tree, markdown, node_types_table, params_table, to_dot
from .errors import MAX_MESSAGE, TreeError
from .nodetypes import NODE_TYPES, RESERVED, NodeType, register_behaviour, register_node_type
from .parser import MAX_TREE_DEPTH, MAX_TREE_NODES, TOP_LEVEL, check_top_level
from .placeholders import MAX_COPIED_VALUES, subtree_parts
from .runspec import RUN_FIELDS, RunSpec, check_node_strategies, check_params, check_strategy, parse_run
from .taskfile import TaskFile, load, validate
from .treenode import TreeNode, check_wiring
from .yamlfile import MAX_FILE_BYTES, MAX_YAML_DEPTH, MAX_YAML_VALUES, YList, YMap, load_yaml

__all__ = [
    "MAX_COPIED_VALUES", "MAX_FILE_BYTES", "MAX_MESSAGE", "MAX_TREE_DEPTH", "MAX_TREE_NODES", "MAX_YAML_DEPTH",
    "MAX_YAML_VALUES", "NODE_TYPES", "RESERVED", "RUN_FIELDS", "TOP_LEVEL", "NodeType", "RunSpec", "TaskFile",
    "TreeError", "TreeNode", "YList", "YMap", "ascii_or_unicode_tree", "check_node_strategies", "check_params",
    "check_strategy", "check_top_level", "check_wiring", "load", "load_yaml", "markdown", "node_types_table",
    "params_table", "parse_run", "register_behaviour", "register_node_type", "subtree_parts", "to_dot", "validate",
]
