"""How the report writes its figures: means ± std, intervals, p-values, the paper's values, tables."""

from __future__ import annotations

import math

from . import paper
from .stats import Estimate

CHECKS = ("net", "image")
CHECK_NAME = {"net": "success network", "image": "top-down image"}
ROBOT_NAME = {"hsr": "HSR", "fetch": "Fetch"}


def is_number(x) -> bool:
    """Whether ``x`` is a finite int or float (not a bool)."""
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


# ----------------------------------------------------------------------------- formatting


def pct(x: float | None, digits: int = 1) -> str:
    """A fraction as a percentage (``0.862`` -> ``86.2 %``); ``—`` for None."""
    return "—" if x is None else f"{100 * x:.{digits}f} %"


def mean_std(e: Estimate, scale: float = 100.0, unit: str = " %", digits: int = 1) -> str:
    """An estimate's mean ± std, scaled (100: fractions as percent) with ``unit``; ``—`` without a mean."""
    if e.mean is None:
        return "—"
    s = f"{scale * e.mean:.{digits}f}"
    if e.std is not None:
        s += f" ± {scale * e.std:.{digits}f}"
    return s + unit


def interval(e: Estimate, scale: float = 100.0, digits: int = 1) -> str:
    """An estimate's 95 % interval as ``[low, high]``, scaled; ``—`` without one."""
    if not e.has_ci:
        return "—"
    return f"[{scale * e.low:.{digits}f}, {scale * e.high:.{digits}f}]"


def sample_size(e: Estimate) -> str:
    """An estimate's sample size, with how many were unmeasured."""
    return str(e.n) + (f" ({e.missing} unmeasured)" if e.missing else "")


def paper_value(pv: paper.PaperValue | None, scale: float = 100.0, unit: str = " %", digits: int = 0) -> str:
    """One of the paper's figures as ``mean ± std unit (n N)``; ``—`` for None."""
    if pv is None:
        return "—"
    s = f"{scale * pv.mean:.{digits}f}"
    if pv.std is not None:
        s += f" ± {scale * pv.std:.{digits}f}"
    s += unit
    return s + (f" (n {pv.n})" if pv.n else "")


def p_value(p: float | None) -> str:
    """A p-value to two significant digits (below 0.001 in scientific notation)."""
    if p is None:
        return "—"
    return f"{p:.2g}" if p >= 0.001 else f"{p:.1e}"


def table(head: list[str], rows: list[list[str]]) -> list[str]:
    """A Markdown table's lines."""
    return ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"] + \
        ["| " + " | ".join(r) + " |" for r in rows]


def method_name(strategy: str) -> str:
    """A strategy's name in the report (the oracle stands for the paper's human)."""
    return {"oracle": "oracle (paper: human)", "analytic": "analytic", "learned": "learned"}.get(strategy, strategy)



def duration(s) -> str:
    """Seconds as ``N s``, ``N.N min`` or ``N.N h``."""
    if not is_number(s):
        return "—"
    s = float(s)
    return f"{s:.0f} s" if s < 120 else f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.1f} h"



def pixels(mean, std=None, median=None) -> str:
    """A pixel error as ``mean ± std px (median m)``."""
    if not is_number(mean):
        return "—"
    s = f"{mean:.1f}" + (f" ± {std:.1f}" if is_number(std) else "") + " px"
    return s + (f" (median {median:.1f})" if is_number(median) else "")

