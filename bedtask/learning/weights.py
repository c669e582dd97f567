"""Reading torch weight files: one line saying why a weights-only ``torch.load`` failed (an extractor file,
:mod:`bedtask.learning.extractor`, or a checkpoint, :mod:`bedtask.learning.model`)."""

from __future__ import annotations

import re


def one_line(e: BaseException, limit: int = 160) -> str:
    """The exception's type and the first line of its message (colour codes removed, cut at ``limit``)."""
    text = [t.strip() for t in re.sub(r"\x1b\[[0-9;]*m", "", str(e)).splitlines() if t.strip()]
    first = text[0] if text else ""
    if len(first) > limit:
        first = first[: limit - 3] + "..."
    return f"{type(e).__name__}: {first}" if first else type(e).__name__


def load_failure(e: BaseException) -> str:
    """One line saying why ``torch.load(weights_only=True)`` failed."""
    lines = [t.strip() for t in re.sub(r"\x1b\[[0-9;]*m", "", str(e)).splitlines() if t.strip()]
    for t in lines:
        if "Unsupported global" in t:
            name = t.split("GLOBAL", 1)[-1].split(" was ")[0].strip()
            return (f"holds Python objects that weights-only loading refuses ({name}; a pickled model?) - "
                    "save its state_dict instead")
    for i, t in enumerate(lines):  # the unpickler's own complaint follows this line
        if t.endswith("WeightsUnpickler error:") and i + 1 < len(lines):
            return f"not a torch weights file ({lines[i + 1][:160]})"
    return f"not a torch weights file ({one_line(e)})"
