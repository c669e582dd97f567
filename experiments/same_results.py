"""Do two runs give the same results?  Compares the ``results.jsonl`` of run folders rollout by rollout,
ignoring what depends on the machine's speed (wall times, inference milliseconds).

    python experiments/same_results.py BEFORE AFTER

BEFORE and AFTER are run folders, or folders of run folders (compared by name).  Prints one line per run
and, for a difference, the first field that differs; exits 1 if any run differs.  Used to check that a
refactoring changes nothing: the same seeds must give the same records.  ``--added FIELD ...`` names fields a
change adds on purpose: present only in AFTER, they are listed, not counted as a difference.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

#: Fields that measure the machine, not the run.
MACHINE = ("wall_time", "ms", "wall_s", "infer_ms")


def _strip(x):
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if k not in MACHINE and not k.endswith("_ms")}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def _records(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "results.jsonl").read_text().splitlines() if line.strip()]


def first_difference(a, b, path: str = "", added: frozenset[str] = frozenset()) -> str | None:
    """The path of the first field where ``a`` and ``b`` differ (``None`` if they are equal); a key in ``added``
    that only ``b`` has is not a difference."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in added and k not in a:
                continue
            if k not in a or k not in b:
                return f"{path}.{k} (only in {'after' if k in b else 'before'})"
            d = first_difference(a[k], b[k], f"{path}.{k}", added)
            if d:
                return d
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return f"{path} (length {len(a)} vs {len(b)})"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = first_difference(x, y, f"{path}[{i}]", added)
            if d:
                return d
        return None
    return None if a == b else f"{path}: {json.dumps(a)} vs {json.dumps(b)}"


def compare(before: Path, after: Path, added: frozenset[str] = frozenset()) -> str | None:
    a = [_strip(r) for r in _records(before)]
    b = [_strip(r) for r in _records(after)]
    if len(a) != len(b):
        return f"{len(a)} rollouts vs {len(b)}"
    for ra, rb in zip(a, b, strict=True):
        d = first_difference(ra, rb, f"rollout {ra.get('rollout')}", added)
        if d:
            return d
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("before", type=Path)
    p.add_argument("after", type=Path)
    p.add_argument("--added", nargs="*", default=[], metavar="FIELD",
                   help="fields the change adds on purpose (only in AFTER): not a difference")
    args = p.parse_args(argv)
    added = frozenset(args.added)
    pairs = [(args.before, args.after)] if (args.before / "results.jsonl").is_file() else [
        (d, args.after / d.name) for d in sorted(args.before.iterdir()) if (d / "results.jsonl").is_file()]
    bad = 0
    for before, after in pairs:
        if not (after / "results.jsonl").is_file():
            print(f"{before.name}: missing in {args.after}")
            bad += 1
            continue
        diff = compare(before, after, added)
        n = len(_records(before))
        print(f"{before.name}: {'same' if diff is None else 'DIFFERENT: ' + diff} ({n} rollouts)")
        bad += diff is not None
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
