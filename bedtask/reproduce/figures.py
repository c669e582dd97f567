"""Measured figures from one source: the files the commands write, included in the pages by one command.

A figures file is JSON, ``{"meta": {...}, "figures": {NAME: {"text": ..., FIELD: ...}}}``, in
``docs/reference/figures/``: ``reproduction.json`` is written by ``bedtask reproduce`` beside its report
(:func:`write_figures`); the others hold what a benchmark or an experiment printed.  A page includes a
figure between two markers::

    <!-- figures:reproduction.wall_per_rollout -->11.6 ± 5.0 s<!-- /figures -->

``SOURCE.NAME`` is the figure's text, ``SOURCE.NAME.FIELD`` one of its fields.  ``python -m
bedtask.reproduce.figures`` rewrites every marked region of README.md and docs/ from the files;
``--check`` changes nothing and exits 1, naming each region whose text differs from its source.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from ..fileio import write_atomic

#: where the figures files live, relative to the repository's root
FIGURES_DIR = Path("docs") / "reference" / "figures"
#: a marked region: its name and the text between the markers
REGION = re.compile(r"<!-- figures:([\w.-]+) -->(.*?)<!-- /figures -->", re.S)

#: the report's headline rows: (label, figure name)
HEADLINE = [
    ("HSR, highest point (analytic)", "coverage.hsr.analytic.net"),
    ("HSR, oracle (paper: human)", "coverage.hsr.oracle.net"),
    ("HSR, learned", "coverage.hsr.learned.net"),
    ("Fetch, highest point (analytic)", "coverage.fetch.analytic.net"),
    ("Fetch, oracle (paper: human)", "coverage.fetch.oracle.net"),
    ("Fetch, learned", "coverage.fetch.learned.net"),
    ("HSR, depth network, Y&B blanket", "transfer.yb"),
    ("HSR, depth network, teal blanket", "transfer.teal"),
    ("HSR, RGB network, Y&B blanket", "rgb.yb"),
    ("HSR, RGB network, teal blanket", "rgb.teal"),
    ("grasp network, pixel error on unseen seeds", "pixel_error_unseen"),
    ("grasp network, pixel error on held-out rollouts of its own collection", "pixel_error"),
    ("Harris corners, pixel error when found", "harris_error"),
]


def short_verdict(text: str) -> str:
    """A verdict cut to its first clause: "within the paper's error" or "differs by −9.1 pp (1.1 × the
    paper's std)"."""
    if text.startswith("within the paper's error"):
        return "within the paper's error"
    return text.split(";")[0]


def headline_table(figures: dict[str, dict]) -> list[str]:
    """The report's first screen: the paper's headline numbers beside ours, with the verdicts (rows whose
    figure was not made are left out); no lines where none was."""
    rows = []
    for label, name in HEADLINE:
        f = figures.get(name)
        if f is None:
            continue
        ours = f"{f['text']} {f.get('ci', '')}".strip()
        rows.append(f"| {label} | {f.get('paper', '—')} | **{ours}** | {f.get('n', '')} | "
                    f"{short_verdict(str(f.get('verdict', '')))} |")
    if not rows:
        return []
    return ["| figure (end coverage unless named) | paper | ours (95 % CI) | n | verdict |",
            "|---|---|---|---|---|", *rows]


def write_figures(path: Path, figures: dict[str, dict], meta: dict) -> None:
    """Write a figures file (replaced whole, or left as it was)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json.dumps({"meta": meta, "figures": figures}, indent=1, ensure_ascii=False,
                                  sort_keys=True) + "\n")


def load_sources(root: Path) -> dict[str, dict[str, dict]]:
    """Every figures file under ``root``'s :data:`FIGURES_DIR`, by its name (the file's stem)."""
    out = {}
    for p in sorted((root / FIGURES_DIR).glob("*.json")):
        out[p.stem] = json.loads(p.read_text(encoding="utf-8"))["figures"]
    return out


def resolve(sources: dict[str, dict[str, dict]], name: str) -> str:
    """The text of region ``name`` (``SOURCE.FIGURE`` or ``SOURCE.FIGURE.FIELD``); a KeyError naming what
    is missing."""
    source, _, rest = name.partition(".")
    if source not in sources:
        raise KeyError(f"no figures file {source}.json (known: {', '.join(sorted(sources))})")
    figs = sources[source]
    if rest in figs:
        return str(figs[rest]["text"])
    fig, _, fld = rest.rpartition(".")
    if fig in figs and fld in figs[fig]:
        return str(figs[fig][fld])
    raise KeyError(f"{source}.json has no figure {rest!r}")


def pages(root: Path) -> list[Path]:
    """The pages that may include figures: README.md and every Markdown page under docs/."""
    return [root / "README.md", *sorted((root / "docs").rglob("*.md"))]


def render(text: str, sources: dict[str, dict[str, dict]]) -> str:
    """``text`` with every marked region's content replaced by its figure."""
    return REGION.sub(lambda m: f"<!-- figures:{m.group(1)} -->{resolve(sources, m.group(1))}<!-- /figures -->",
                      text)


def stale(root: Path) -> list[str]:
    """``page: region: page says X, source says Y`` for every region whose text differs from its source."""
    sources = load_sources(root)
    out = []
    for page in pages(root):
        for m in REGION.finditer(page.read_text(encoding="utf-8")):
            try:
                want = resolve(sources, m.group(1))
            except KeyError as exc:
                out.append(f"{page.relative_to(root)}: {m.group(1)}: {exc.args[0]}")
                continue
            if m.group(2) != want:
                out.append(f"{page.relative_to(root)}: {m.group(1)}: the page says {m.group(2)!r}, "
                           f"its source {want!r}")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bedtask.reproduce.figures",
                                 description="rewrite the marked figure regions of README.md and docs/ from "
                                             "docs/reference/figures/*.json")
    ap.add_argument("--root", default=".", help="the repository's root (default: the current folder)")
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 naming each stale region")
    args = ap.parse_args(argv)
    root = Path(args.root)
    problems = stale(root)
    if args.check or any(": no figures file" in p or ": has no figure" in p for p in problems):
        for p in problems:
            print(p, file=sys.stderr)
        return 1 if problems else 0
    sources = load_sources(root)
    for page in pages(root):
        text = page.read_text(encoding="utf-8")
        new = render(text, sources)
        if new != text:
            write_atomic(page, new)
            print(f"wrote {page.relative_to(root)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
