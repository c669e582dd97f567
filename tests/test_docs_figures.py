"""Every measured figure comes from one source: the pages include the figures files of docs/reference/figures/
through marked regions (``python -m bedtask.reproduce.figures`` writes them), a region that differs from its
source fails, and a page that types one of the figures the pages used to disagree on, instead of including it,
fails too."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from bedtask.reproduce.figures import REGION, load_sources, main, pages, resolve, stale

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^```.*?^```", re.S | re.M)
GENERATED = re.compile(r"<!-- generated: .*?<!-- end generated -->", re.S)
#: the report of ``bedtask reproduce`` is its figures file's own rendering (tests/test_reproduce_report.py)
REPORT = ROOT / "docs" / "reference" / "reproduction.md"

#: figures the pages stated differently before they came from one source: a page that types one (a number
#: where the region belongs) fails.  Each: a pattern that matches the figure typed, in prose.
#: within one sentence: no full stop (but a decimal point), no table cell border, no blank line
S = r"(?:[^.\n|]|\n(?!\n)|(?<=\d)\.(?=\d))"
TYPED = {
    "a rollout's wall time": rf"rollout{S}{{0,80}}?\btakes\s+(?:about\s+)?\d",
    "the test suite's time": rf"(?:suite|tests)\b{S}{{0,40}}?\b\d+(?:\.\d+)?\s*(?:min|minutes)\b",
    "the fast lane's time": rf"fast lane{S}{{0,60}}?\d+\s*(?:s|min|minutes)\b",
    "the oracle's lead over the highest point": rf"oracle (?:led|leads) the highest point{S}*?(?:after|today){S}*?\d",
    "Harris's error": rf"Harris{S}{{0,80}}?\b(?!175 px)\d+(?:\.\d+)? px",
    "the paper's pick-point error": rf"paper{S}{{0,20}}?\b27 px\b(?!\s*cross)",
    "the success network's error rates": rf"(?:misses|missed|false .covered.){S}{{0,30}}?\d+(?:\.\d+)?\s*%",
    "the held-out frames": r"\b\d+ held-out frames",
    "the learned coverage": rf"learned{S}{{0,60}}?\d+\.\d ± \d+\.\d %",
    "the training recipe's time": r"(?:about|takes)\s+(?:two|three|\d+(?:\.\d+)?)\s*(?:and a half\s+)?(?:h|hours)\b",
}


def _prose(page: Path) -> str:
    """The page without its code blocks, generated blocks and included figures (a region becomes its name)."""
    text = page.read_text(encoding="utf-8")
    text = REGION.sub(lambda m: f"[{m.group(1)}]", text)
    return FENCE.sub("", GENERATED.sub("", text))


def test_there_are_sources_and_regions():
    sources = load_sources(ROOT)
    assert {"reproduction", "comparison", "test_suite", "learning"} <= set(sources)
    for name in sources:
        meta = json.loads((ROOT / "docs/reference/figures" / f"{name}.json").read_text())["meta"]
        assert meta.get("made_by"), f"{name}.json: say which command made it"
    used = {m.group(1) for p in pages(ROOT) for m in REGION.finditer(p.read_text(encoding="utf-8"))}
    assert len(used) >= 30 and "reproduction.wall_per_rollout" in used


def test_every_region_is_what_its_source_says():
    assert stale(ROOT) == [], "run `python -m bedtask.reproduce.figures` to include the sources' figures"


@pytest.mark.parametrize("page", [p for p in pages(ROOT) if p != REPORT], ids=lambda p: str(p.relative_to(ROOT)))
def test_no_page_types_a_figure_that_has_a_source(page):
    text = _prose(page)
    typed = [f"{what}: {m.group(0)!r}" for what, pat in TYPED.items() for m in re.finditer(pat, text)]
    assert typed == [], f"{page.relative_to(ROOT)}: include these from docs/reference/figures/ instead: {typed}"


def _fake_repo(tmp_path: Path, page_text: str) -> Path:
    (tmp_path / "docs/reference/figures").mkdir(parents=True)
    (tmp_path / "docs/reference/figures/bench.json").write_text(json.dumps(
        {"meta": {"made_by": "python benchmarks/bench.py"}, "figures": {"step": {"text": "10.3 ms", "n": 8}}}))
    (tmp_path / "README.md").write_text("# r\n")
    (tmp_path / "docs/page.md").write_text(page_text)
    return tmp_path


def test_a_region_that_differs_from_its_source_fails_and_the_generator_rewrites_it(tmp_path, capsys):
    root = _fake_repo(tmp_path, "A step takes <!-- figures:bench.step -->9.9 ms<!-- /figures --> "
                                "over <!-- figures:bench.step.n -->8<!-- /figures --> seeds.\n")
    assert stale(root) == ["docs/page.md: bench.step: the page says '9.9 ms', its source '10.3 ms'"]
    assert main(["--root", str(root), "--check"]) == 1
    assert main(["--root", str(root)]) == 0
    assert (root / "docs/page.md").read_text() == ("A step takes <!-- figures:bench.step -->10.3 ms<!-- /figures -->"
                                                   " over <!-- figures:bench.step.n -->8<!-- /figures --> seeds.\n")
    assert stale(root) == [] and main(["--root", str(root), "--check"]) == 0


def test_a_region_naming_no_figure_is_refused(tmp_path, capsys):
    root = _fake_repo(tmp_path, "<!-- figures:bench.stpe -->x<!-- /figures -->\n"
                                "<!-- figures:nope.a -->y<!-- /figures -->")
    assert main(["--root", str(root)]) == 1
    err = capsys.readouterr().err
    assert "bench.json has no figure 'stpe'" in err and "no figures file nope.json (known: bench)" in err
    with pytest.raises(KeyError):
        resolve(load_sources(root), "bench.stpe")


def test_a_typed_figure_is_caught():
    text = "A rollout of the paper's tree takes 8–12 s wall. The whole suite takes 26 min; the paper reports 27 px."
    hits = [what for what, pat in TYPED.items() if re.search(pat, text)]
    assert hits == ["a rollout's wall time", "the test suite's time", "the paper's pick-point error"]
