"""One parameter system: every node type, strategy and checker declares its constructor's keyword arguments as
:class:`~bedtask.nodespec.Param` specs, with the constructor's defaults."""

from __future__ import annotations

import inspect

import pytest

from bedtask.checkers import CHECKERS
from bedtask.nodespec import REQUIRED, Param
from bedtask.pickpoints import STRATEGIES
from bedtask.trees import NODE_TYPES

#: Constructor arguments that are not parameters: the node's name, its blackboard keys, its children.
STRUCTURAL = {"self", "name", "keys", "child", "children"}


def _constructors():
    for name in NODE_TYPES.names():
        nt = NODE_TYPES.get(name)
        if nt.kind != "subtree":  # Subtree is expanded by the parser, never built
            yield f"node type {name}", nt.constructor, nt.params
    for name in STRATEGIES.names():
        cls = STRATEGIES.get(name)
        yield f"strategy {name}", cls, cls.PARAMS
    for name in CHECKERS.names():
        cls = CHECKERS.get(name)
        yield f"checker {name}", cls, cls.PARAMS


CASES = list(_constructors())


def test_every_node_type_strategy_and_checker_is_covered():
    kinds = {label.rsplit(" ", 1)[0] for label, _, _ in CASES}
    assert kinds == {"node type", "strategy", "checker"}
    assert len(CASES) == len(NODE_TYPES.names()) - 1 + len(STRATEGIES.names()) + len(CHECKERS.names())


@pytest.mark.parametrize(("label", "constructor", "params"), CASES, ids=[c[0] for c in CASES])
def test_declared_params_match_the_constructor(label, constructor, params):
    assert constructor is not None, f"{label}: no constructor to compare its PARAMS with"
    assert isinstance(params, dict), f"{label}: PARAMS must be a dict of Param"
    assert all(isinstance(p, Param) for p in params.values()), label
    sig = inspect.signature(constructor)
    args = {n: p for n, p in sig.parameters.items()
            if n not in STRUCTURAL and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
    assert set(args) == set(params), f"{label}: constructor takes {sorted(args)}, PARAMS declares {sorted(params)}"
    for n, p in args.items():
        declared = params[n].default
        if p.default is inspect.Parameter.empty:
            assert declared is REQUIRED, f"{label}: {n} is required by the constructor, declared default {declared!r}"
        else:
            assert declared is not REQUIRED, f"{label}: {n} is declared required, the constructor defaults it"
            assert declared == p.default, f"{label}: {n} declared default {declared!r}, constructor's {p.default!r}"
