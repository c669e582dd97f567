"""Blanket presets: colour, texture and material of the paper's three blankets.

* ``white`` — the training blanket: off-white with a red mark at each free
  corner.  The marks live in the texture only, so they show in RGB and never
  in depth, exactly like the paint the authors used to auto-label pick points.
* ``yb`` — the yellow-and-blue (Y&B) pattern: thinner and lighter.
* ``teal`` — stiffer and less elastic, heavier, with a thin white sheet pinned
  beneath it (``underside_rgb``): its underside and its edge render off-white
  where they face the camera (folds turned over, the rim), as in the paper,
  where that white misled the RGB-trained network.  The sheet is render-only
  (:class:`bedtask_drivers.sim.cameras.UndersideLayer`): physics and depth are those of
  the blanket alone; ``with_(underside_rgb=None)`` removes it.

Textures are made procedurally (no files to ship) and are deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from bedtask.errors import ConfigError
from bedtask.registry import Registry

#: Texture resolution in texels per metre of cloth.
TEXELS_PER_M = 400


@dataclass(frozen=True)
class BlanketPreset:
    """Material and look of one blanket.

    Sizes are metres, masses kilograms; ``young`` is the shell's Young modulus
    (Pa) and ``thickness`` its shell thickness, which together set stretch and
    bending stiffness (bending rigidity grows with thickness cubed).
    """

    name: str
    rgb: tuple[int, int, int]
    mass: float = 0.35
    young: float = 3e4
    poisson: float = 0.2
    thickness: float = 0.002
    damping: float = 0.02
    #: sliding friction (cloth on cloth; cloth on the sheet slides with the larger of this and the sheet's)
    friction: float = 0.5
    #: cloth grid: points along the bed's length and width, and their spacing
    count: tuple[int, int] = (25, 19)
    spacing: float = 0.04
    pattern: str = "plain"
    corner_marks: bool = False
    #: colour of a thin sheet pinned beneath the blanket (teal's white one): the blanket's underside and
    #: edge render in it, plain (never with corner marks); render only.  None: one colour on both faces
    underside_rgb: tuple[int, int, int] | None = None
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.underside_rgb is not None:
            rgb = tuple(int(c) for c in self.underside_rgb)
            if len(rgb) != 3 or not all(0 <= c <= 255 for c in rgb):
                raise ConfigError(f"blanket {self.name!r}: underside_rgb must be three values 0-255, "
                                  f"not {self.underside_rgb!r}")
            object.__setattr__(self, "underside_rgb", rgb)

    @property
    def size(self) -> tuple[float, float]:
        """(length, width) of the blanket in metres."""
        return (self.count[0] - 1) * self.spacing, (self.count[1] - 1) * self.spacing

    def with_(self, **changes) -> BlanketPreset:
        """A copy with some fields changed (for experiments)."""
        return replace(self, **changes)

    def texture(self) -> np.ndarray:
        """The RGB texture (rows along the blanket's width, columns along its length), uint8."""
        length, width = self.size
        w, h = int(round(length * TEXELS_PER_M)), int(round(width * TEXELS_PER_M))
        rng = np.random.default_rng(sum(map(ord, self.name)))  # deterministic per preset
        img = np.empty((h, w, 3), np.float32)
        img[:] = self.rgb
        if self.pattern == "plaid":
            # yellow base, two widths of light-blue bands in both directions
            blue = np.array(self.extra.get("band_rgb", (115, 165, 230)), np.float32)
            period, band = int(0.12 * TEXELS_PER_M), int(0.035 * TEXELS_PER_M)
            thin = int(0.008 * TEXELS_PER_M)
            xs, ys = np.arange(w), np.arange(h)
            bx = (xs % period) < band
            by = (ys % period) < band
            tx = ((xs + period // 2) % period) < thin
            ty = ((ys + period // 2) % period) < thin
            m = by[:, None] | bx[None, :]
            img[m] = 0.55 * img[m] + 0.45 * blue
            mt = ty[:, None] | tx[None, :]
            img[mt] = blue
        # fabric weave: fine noise, slightly blurred
        noise = rng.normal(0, 6, (h, w)).astype(np.float32)
        img += cv2.GaussianBlur(noise, (0, 0), 0.8)[..., None]
        if self.corner_marks:
            # red marks at the two free corners (far end of the blanket: last columns)
            r = int(0.03 * TEXELS_PER_M)
            for row in (0, h - 1):
                cv2.circle(img, (w - 1, row), r, (200, 25, 30), -1)
        return np.clip(img, 0, 255).astype(np.uint8)

    def underside_texture(self) -> np.ndarray | None:
        """The texture of the sheet beneath the blanket (plain weave, no marks; same shape as
        :meth:`texture`), or None without one."""
        if self.underside_rgb is None:
            return None
        sheet = replace(self, name=f"{self.name}-underside", rgb=self.underside_rgb, pattern="plain",
                        corner_marks=False, underside_rgb=None)
        return sheet.texture()


BLANKETS = Registry("blanket")


def _register(p: BlanketPreset) -> BlanketPreset:
    BLANKETS.register(p.name, lambda p=p, **kw: p.with_(**kw))
    return p


WHITE = _register(BlanketPreset("white", rgb=(236, 236, 230), corner_marks=True))
YB = _register(BlanketPreset("yb", rgb=(228, 196, 52), mass=0.22, young=2e4, thickness=0.0012,
                             damping=0.015, pattern="plaid", friction=0.4))
TEAL = _register(BlanketPreset("teal", rgb=(0, 122, 124), mass=0.45, young=1.0e5, thickness=0.0022,
                               damping=0.03, friction=0.6, underside_rgb=WHITE.rgb))


def get_blanket(name_or_preset: str | BlanketPreset, **overrides) -> BlanketPreset:
    """The preset called ``name`` (``white``, ``yb``, ``teal``), with optional field overrides."""
    if isinstance(name_or_preset, BlanketPreset):
        return name_or_preset.with_(**overrides) if overrides else name_or_preset
    name = {"y&b": "yb", "y_b": "yb"}.get(str(name_or_preset).lower(), str(name_or_preset).lower())
    try:
        return BLANKETS.create(name, **overrides)
    except ConfigError:
        raise
    except TypeError as exc:
        raise ConfigError(f"blanket {name!r}: {exc}") from None
