"""The paper's numbers as data, each with where the paper gives it, and the known causes of differences.

Seita et al., "Deep Transfer Learning of Pick Points on Fabric for Robot Bed-Making" (``seed/paper.tex``).
Sections, figures and tables are numbered as that text numbers them: Sec. 3.2 the grasp network, Sec. 5.1
its training (Fig. 6, Fig. 7), Sec. 5.2 Harris corners (Fig. 8), Sec. 5.3 the robot experiments (Fig. 9:
white blanket; Fig. 11: other blankets), Sec. 5.4 timing (Table 1).

Coverages are fractions (0-1) as ``results.jsonl`` holds them; times in seconds; pixel errors in pixels of
the 640 × 480 image.  The simulation's ``oracle`` strategy stands in for the paper's human supervisor.

:data:`CAUSES` lists what this project has measured (or built in) that explains a difference from the
paper, each with the document or code that shows it; nothing else may be called a cause.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperValue:
    """A number the paper reports: its mean, its standard deviation and sample size where it gives them."""

    mean: float
    std: float | None = None
    n: int | None = None
    where: str = ""
    note: str = ""


ROBOTS = ("hsr", "fetch")
#: our strategy names, in the paper's order of Fig. 9
METHODS = ("analytic", "oracle", "learned")
#: what the paper calls each of our strategies
PAPER_METHOD = {"analytic": "analytic highest point", "oracle": "human supervisor",
                "learned": "learned grasp network (depth)"}
BLANKETS = ("white", "yb", "teal")
BLANKET_NAME = {"white": "white", "yb": "Y&B", "teal": "teal"}

_FIG9 = "Sec. 5.3.3–5.3.5, Fig. 9"

#: end coverage on the white blanket, per (robot, strategy); the oracle is the paper's human supervisor
COVERAGE: dict[tuple[str, str], PaperValue] = {
    ("hsr", "analytic"): PaperValue(0.85, 0.08, 24, _FIG9),
    ("fetch", "analytic"): PaperValue(0.81, 0.15, 15, _FIG9),
    ("hsr", "oracle"): PaperValue(0.96, 0.04, 24, _FIG9, "human supervisor clicking on the depth image"),
    ("fetch", "oracle"): PaperValue(0.93, 0.10, 15, _FIG9, "human supervisor clicking on the depth image"),
    ("hsr", "learned"): PaperValue(0.93, 0.07, 24, _FIG9),
    ("fetch", "learned"): PaperValue(0.90, 0.09, 19, _FIG9),
}
#: the start coverage appears only as bars in Fig. 9; the text gives no number
COVERAGE_START_NOTE = "the paper shows the start coverage only as bars in Fig. 9, without numbers"

#: mean grasps per rollout (at most 8), per (robot, strategy): the paper gives no spread
GRASPS: dict[tuple[str, str], PaperValue] = {
    ("hsr", "analytic"): PaperValue(6.2, None, 24, "Sec. 5.3.6"),
    ("fetch", "analytic"): PaperValue(4.9, None, 15, "Sec. 5.3.6"),
    ("hsr", "learned"): PaperValue(4.4, None, 24, "Sec. 5.3.6"),
    ("fetch", "learned"): PaperValue(4.3, None, 19, "Sec. 5.3.6"),
    ("hsr", "oracle"): PaperValue(2.8, None, 24, "Sec. 5.3.6"),
    ("fetch", "oracle"): PaperValue(3.0, None, 15, "Sec. 5.3.6"),
}

#: two-sided Mann-Whitney U p-values of end coverage, (robot, strategy A, strategy B): HSR only
MANN_WHITNEY: dict[tuple[str, str, str], PaperValue] = {
    ("hsr", "analytic", "learned"): PaperValue(0.00034, None, 24, "Sec. 5.3.5"),
    ("hsr", "learned", "oracle"): PaperValue(0.0889, None, 24, "Sec. 5.3.5", "learned versus the human"),
}

_FIG11 = "Sec. 5.3.7, Fig. 11"
#: the depth network trained on the white blanket, HSR, per blanket (white: Fig. 9's learned HSR result)
TRANSFER: dict[str, PaperValue] = {
    "white": COVERAGE[("hsr", "learned")],
    "yb": PaperValue(0.92, 0.05, 24, _FIG11, "thinner blanket"),
    "teal": PaperValue(0.93, 0.05, 24, _FIG11, "less elastic, a thin white sheet pinned under it"),
}
#: Mann-Whitney p between blankets for the depth network, HSR, 24 rollouts each
TRANSFER_MANN_WHITNEY: dict[tuple[str, str], PaperValue] = {
    ("white", "yb"): PaperValue(0.227, None, 24, _FIG11),
    ("white", "teal"): PaperValue(0.844, None, 24, _FIG11),
    ("teal", "yb"): PaperValue(0.327, None, 24, _FIG11),
}
#: the RGB-trained grasp network, HSR; the paper reports no RGB result on the white blanket nor its n
RGB: dict[str, PaperValue] = {
    "yb": PaperValue(0.86, 0.08, None, "Sec. 5.3.8, Fig. 11"),
    "teal": PaperValue(0.86, 0.08, None, "Sec. 5.3.8, Fig. 11"),
}

#: grasp network pixel error: the converged 10-fold validation error (no spread given) ...
PIXEL_CONVERGED = PaperValue(27.0, None, None, "Sec. 5.1, Fig. 6 (left)", "10-fold cross-validation, converged")
#: ... and the error on a held-out set of 205 images after training on the other 1813
PIXEL_HELD_OUT = PaperValue(30.0, None, 205, "Sec. 5.1, Fig. 7", "about 30 px with all 1813 training images")
#: the data-size ablation: five training sets, the paper gives the curve's shape only
DATA_SIZE_FRACTIONS = ("1/9", "2/9", "4/9", "6/9", "9/9")
DATA_SIZE_NOTE = ("Fig. 7 gives no numbers but these: 205 held-out images; training sets of 1/9, 2/9, 4/9, 6/9 "
                  "and all of 1813 images (201 to 1813); about 30 px with all of them, and diminishing returns "
                  "from about 2/3 (1208 images), which attain almost the same error")
#: Harris corners on 202 depth images: no corner on 20 (10 %), 175.0 px when one was found (no spread)
HARRIS_NO_CORNER = PaperValue(20 / 202, None, 202, "Sec. 5.2", "20 of 202 images")
HARRIS_ERROR = PaperValue(175.0, None, 182, "Sec. 5.2", "about 6× the grasp network's error")
#: training everything (no frozen layers) converged to about twice the frozen network's pixel error
FULL_OVER_FROZEN = PaperValue(2.0, None, None, "Sec. 3.2", "full training's pixel error over the frozen one's")
#: the success network (the same architecture, deciding whether the near side is covered): no accuracy given
SUCCESS_NOTE = "the paper gives no accuracy for its success network (Sec. 5.3.1 describes it)"

#: Table 1 (Sec. 5.4): seconds per (robot, phase); "forward" is the grasp network's pass on a Titan Xp GPU
TIMING: dict[tuple[str, str], PaperValue] = {
    ("hsr", "move"): PaperValue(32.0, 2.0, 144, "Sec. 5.4, Table 1"),
    ("hsr", "grasp"): PaperValue(18.0, 2.0, 706, "Sec. 5.4, Table 1"),
    ("hsr", "forward"): PaperValue(0.1, 0.2, 491, "Sec. 5.4, Table 1", "the text says 0.1 ± 0.02 s"),
    ("fetch", "move"): PaperValue(29.0, 22.0, 49, "Sec. 5.4, Table 1"),
    ("fetch", "grasp"): PaperValue(88.0, 19.0, 201, "Sec. 5.4, Table 1"),
    ("fetch", "forward"): PaperValue(0.1, 0.2, 82, "Sec. 5.4, Table 1", "the text says 0.1 ± 0.02 s"),
}
PHASES = {"move": "moving to a side", "grasp": "grasp execution", "forward": "grasp network pass"}


@dataclass(frozen=True)
class Cause:
    """Something known about why the simulation's figure can differ from the paper's.

    ``kind``: ``"measured"`` (a document measured it), ``"by construction"`` (the simulation is built so;
    ``source`` is the code) or ``"context"`` (a known difference of set-up that nobody measured as a cause:
    it never replaces "cause unknown").  ``topics``: the figures it bears on (see :func:`causes_for`).
    ``bound``: where the cause accounts for at most this much (in the figure's units), else ``None``.
    """

    topics: tuple[str, ...]
    text: str
    source: str
    kind: str = "measured"
    bound: float | None = None

    @property
    def is_cause(self) -> bool:
        return self.kind in ("measured", "by construction")


CAUSES: tuple[Cause, ...] = (
    Cause(("coverage:analytic",),
          "two simulation choices measurably move the highest point's HSR coverage towards the paper's, on the "
          "same seeds: pinning only the blanket's two head corners instead of its whole head row, and a stiffer "
          "force stop (at more grasps); neither moves the oracle", "docs/reference/reproduction.md"),
    Cause(("coverage:oracle",),
          "about 30 % of the oracle's attempts find the nearest corner folded under, and a diagonal fold often "
          "survives the first side's pull", "docs/reference/comparison.md"),
    Cause(("coverage:analytic",),
          "why the highest point loses to the oracle here (measured against the oracle, not against the real "
          "robots): it is usually the middle of a fold, and pulling it draws the blanket taut against its "
          "pinned head, so 90 % of its HSR pulls stop early (26 % of the oracle's)", "docs/reference/comparison.md",
          kind="context"),
    Cause(("coverage:learned", "transfer", "rgb"),
          "learned runs vary with the CPU: the same 20-seed learned HSR run gave 84.3, 84.5 and 86.1 % on three "
          "machines", "docs/reference/simulation.md", bound=0.02),
    Cause(("coverage:learned",),
          "not the grasp network's pixel error: every network recipe tried ended within about 2 percentage "
          "points of task coverage on 20 seeds, from 60 px to 20 px held-out error", "docs/reference/history.md",
          kind="context"),
    Cause(("coverage:oracle", "grasps:oracle", "mann_whitney:learned-oracle"),
          "the oracle is not a person: it picks the simulator's true nearest free corner (the nearest visible "
          "cloth along it when the corner is folded under, the nearest reachable blanket when it is out of "
          "reach)", "bedtask/pickpoints/oracle.py", kind="context"),
    Cause(("coverage", "mann_whitney"),
          "the cloth model matters: before the simulation's calibration (a stiff pinch, fabric-on-fabric "
          "friction) the oracle led the highest point by 7.0 ± 2.9 pp on the HSR, after it by 13.4 ± 4.7 pp",
          "docs/reference/history.md", kind="context"),
    Cause(("grasps",),
          "the number of grasps follows the coverage check: the image check passes a side at 90 % of its "
          "top-down coverage; the success network misses some covered frames and calls some uncovered ones "
          "covered (its rates: the success network's row of the networks' table)", "docs/reference/learning.md",
          kind="context"),
    Cause(("mann_whitney", "transfer_mw"),
          "a p-value depends on the number of rollouts: the paper had 24 per HSR method (15-19 on the Fetch)",
          "the paper, Sec. 5.3.2", kind="context"),
    Cause(("transfer", "rgb"),
          "the simulated Y&B and teal blankets are presets (Y&B thinner and lighter, teal stiffer and less "
          "elastic) following the paper's description, not measurements of the real blankets",
          "docs/reference/simulation.md", kind="context"),
    Cause(("transfer:teal", "rgb:teal"),
          "the teal blanket's white sheet underneath is modelled in its look only (its underside and edge render "
          "off-white, as the sheet the paper's RGB network picked along), not as a second cloth",
          "docs/reference/simulation.md", kind="context"),
    Cause(("pixel_error", "frozen_full", "forward"),
          "the grasp network is not the paper's: a 388 k-parameter extractor pre-trained on synthetic depth "
          "scenes (no YOLO weights are downloaded) with five heatmap heads, not YOLO's 32 M frozen parameters "
          "with a regression head", "docs/reference/learning-extractor.md", kind="context"),
    Cause(("pixel_error",),
          "labels come from the simulated red mark seen in RGB, median 8.2 px (mean 21.2 ± 54.7 px) from the "
          "simulator's true corner; a few wrong-corner picks set the mean (7 % of frames over 50 px)",
          "docs/reference/learning.md", kind="context"),
    Cause(("pixel_error",),
          "the held-out frames are rollouts of the training collection; on rollouts collected apart (seeds no "
          "dataset used) the shipped network's error is higher: the figure `unseen` of "
          "docs/reference/figures/pixel_gap.json, made by experiments/pixel_gap.py, and this report's error on "
          "unseen seeds", "docs/reference/figures/pixel_gap.json", kind="context"),
    Cause(("harris_error",),
          "simulated corners are sharper in depth than real ones, so Harris does far better here than on the "
          "paper's real images", "docs/reference/comparison.md"),
    Cause(("harris_no_corner",),
          "the harris strategy fills no-return pixels and drops corners weaker than an ideal 2 cm depth step "
          "(its defaults), beyond the paper's OpenCV settings", "docs/reference/strategies.md", kind="context"),
    Cause(("frozen_full",),
          "here fine-tuning the whole grasp network lowers the held-out error (31.8 to about 20 px), and the "
          "extractor was pre-trained on depth-like images, while the paper's YOLO was trained on RGB",
          "docs/reference/learning.md", kind="context"),
    Cause(("timing:move", "timing:grasp"),
          "the simulated robots draw each move between the sides and each grasp-pull's robot time from a "
          "log-normal with the paper's Table 1 mean and std: agreement checks the bookkeeping, not a robot",
          "drivers/sim/robots.py", kind="by construction"),
    Cause(("timing:grasp",),
          "a grasp that misses costs the simulated robot 1.6 × its approach (40 % of its drawn duration) and a "
          "slip what was done until it, so failed grasps shorten the mean", "drivers/sim/robots.py",
          kind="by construction"),
    Cause(("forward",),
          "a different network on a different machine: this one runs on one CPU core, in double precision "
          "(its time alone and inside a run: the performance page); the paper's YOLO ran on a Titan Xp",
          "docs/reference/performance.md"),
)


def causes_for(topic: str) -> list[Cause]:
    """The causes bearing on ``topic``: those listed for it and for its family (``"coverage:analytic"`` also
    gets ``"coverage"``'s)."""
    family = topic.split(":", 1)[0]
    return [c for c in CAUSES if topic in c.topics or family in c.topics]
