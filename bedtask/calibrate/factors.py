"""The simulation choices ``bedtask causes`` varies and ``bedtask calibrate`` fits, as driver parameters.

A factor is a named setting of the simulated robots (:data:`FACTORS`), or any field given by its path
(``physics.sheet_friction``): ``physics.``, ``grasp.``, ``sensor.``, ``robot.`` and ``material.`` fields are the
mappings the simulated drivers turn into their dataclasses (``bedtask_drivers.sim.overrides``), a bare name a
driver parameter of its own (``max_tosses``).  :func:`driver_params` makes the ``run: drivers: NAME: {...}``
entry of a set of values; bedtask never imports the drivers, so the values travel as plain data.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError

#: the mappings a path's first part may name (``bedtask_drivers.sim.overrides``); ``tree.TYPE.PARAM`` is a parameter
#: of every node of that type in the task file instead (:func:`set_tree_params`)
SECTIONS = ("physics", "grasp", "sensor", "robot", "material", "tree")


@dataclass(frozen=True)
class Factor:
    """One simulation choice: where it goes (``path``), its default (``None``: the robot's or the preset's own),
    the levels a study tries by default, the range a calibration searches, and what it is."""

    name: str
    path: str
    default: Any
    levels: tuple = ()
    low: float | None = None
    high: float | None = None
    log: bool = False
    text: str = ""

    @property
    def numeric(self) -> bool:
        return self.low is not None and self.high is not None


#: The issue's simulation choices that the simulation takes as parameters (defaults: drivers/sim/config.py,
#: drivers/sim/blankets.py's white preset, drivers/sim/robots.py's robots).
FACTORS: dict[str, Factor] = {f.name: f for f in (
    Factor("head_pin", "physics.head_pin", "row", ("corners",),
           text="how the blanket's head end is held: its whole head row, or its two head corners only"),
    Factor("sheet_friction", "physics.sheet_friction", 0.5, (0.3, 0.7), 0.2, 1.0,
           text="sliding friction of the bottom sheet"),
    Factor("blanket_friction", "material.friction", None, (0.3, 0.7), 0.2, 1.0,
           text="sliding friction of the blanket (cloth on cloth; on the sheet the larger of the two)"),
    Factor("pinch_vertices", "physics.pinch_vertices", 9, (3, 5),
           text="cloth vertices the pinch holds (within 1.5 grid spacings of the grasped one)"),
    Factor("pinch_solref", "physics.pinch_solref", 0.04, (0.08, 0.16), 0.04, 0.2, log=True,
           text="softness of the pinch (MuJoCo solref time constant, s; at least 2 dt)"),
    Factor("slip_prob", "grasp.slip_prob", 0.06, (0.0, 0.15), 0.0, 0.3,
           text="chance that the cloth slips out at a random moment of a pull"),
    Factor("max_hold_force", "grasp.max_hold_force", 12.0, (9.5, 16.0), 9.5, 20.0,
           text="the pinch slips above this pull force (N)"),
    Factor("stop_force", "grasp.stop_force", 9.0, (6.0, 12.0), 4.0, 15.0,
           text="the pull stops early above this force (N; the paper's HSR: 15 N)"),
    Factor("lift_height", "grasp.lift_height", 0.07, (0.04, 0.12), 0.02, 0.15,
           text="lift above the grasp point during a pull (m)"),
    Factor("pull_speed", "grasp.pull_speed", 0.45, (0.3, 0.6), 0.2, 0.8, text="pull speed (m/s)"),
    Factor("pull_beyond", "tree.GraspPull.beyond", 0.03, (0.0, 0.08), 0.0, 0.15,
           text="the pull's length: its target lies this far past the bed's corner (m; the tree's GraspPull)"),
    Factor("blanket_young", "material.young", None, (1.5e4, 6e4), 1e4, 1.2e5, log=True,
           text="the blanket's Young modulus (Pa): stretch and bending stiffness"),
    Factor("blanket_mass", "material.mass", None, (0.25, 0.45), 0.15, 0.6, text="the blanket's mass (kg)"),
    Factor("blanket_thickness", "material.thickness", None, (0.0012, 0.003), 0.001, 0.004, log=True,
           text="the blanket's shell thickness (m): bending rigidity grows with its cube"),
    Factor("camera_height", "robot.camera_height", None, (1.1, 1.3), 1.0, 1.45,
           text="the head camera's height above the floor (m; HSR 1.20, Fetch 1.30)"),
    Factor("camera_standoff", "robot.camera_standoff", None, (0.5, 0.8), 0.4, 0.9,
           text="the head camera's horizontal distance from the bed's long edge (m; HSR 0.60, Fetch 0.70)"),
    Factor("camera_look_at", "robot.look_at_y", None, (-0.1, 0.1), -0.15, 0.15,
           text="where the head camera looks, from the bed's centre line towards the robot (m)"),
)}


def factor(name: str) -> Factor:
    """The factor called ``name`` (:data:`FACTORS`), or one for a field path (``grasp.stop_force``); a ConfigError
    naming the known ones otherwise."""
    if name in FACTORS:
        return FACTORS[name]
    section, dot, field = name.partition(".")
    if dot and section in SECTIONS and all(part.isidentifier() for part in field.split(".")) \
            and field.count(".") == (1 if section == "tree" else 0):
        return Factor(name, name, None)
    if not dot and name in ("max_tosses",):
        return Factor(name, name, None)
    raise ConfigError(f"unknown factor {name!r}: give one of {', '.join(FACTORS)}, or a field as "
                      f"SECTION.FIELD with SECTION one of {', '.join(SECTIONS)}")


def parse_level(text: str) -> Any:
    """A level as written on the command line: a number where it reads as one, ``true``/``false``, else text."""
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text
    if value is None or isinstance(value, list | dict):
        raise ConfigError(f"level {text!r} is not a single value")
    return value


def parse_factors(items: list[str]) -> list[tuple[Factor, tuple]]:
    """``--factor NAME[=L1,L2,...]`` options as (factor, levels); without levels the factor's own (a ConfigError
    for a factor without any, a level equal to the default, or a factor given twice).  ``all`` adds every factor
    of :data:`FACTORS` not given otherwise, at its own levels."""
    out: list[tuple[Factor, tuple]] = []
    if "all" in items:  # every factor of FACTORS at its own levels
        items = [i for i in items if i != "all"] + [n for n in FACTORS if not any(
            i.partition("=")[0].strip() == n for i in items)]
    for item in items:
        name, eq, text = item.partition("=")
        f = factor(name.strip())
        if any(g.name == f.name for g, _ in out):
            raise ConfigError(f"--factor {f.name} is given twice")
        if eq and not all(t.strip() for t in text.split(",")):
            raise ConfigError(f"--factor {item!r} has an empty level")
        levels = tuple(parse_level(t.strip()) for t in text.split(",")) if eq else f.levels
        if not levels:
            raise ConfigError(f"--factor {f.name} has no default levels: give them (--factor {f.name}=A,B)")
        if f.default is not None and any(lv == f.default for lv in levels):
            raise ConfigError(f"--factor {f.name}: {f.default!r} is its default, not a level to vary it to")
        out.append((f, levels))
    return out


def driver_params(values: Mapping[str, Any], base: Mapping[str, Any] | None = None) -> dict:
    """The driver parameters that set ``values`` (``{path: value}``; ``tree.`` paths left out), over ``base`` (a
    task file's entry): ``{"physics.sheet_friction": 0.7}`` is ``{"physics": {"sheet_friction": 0.7}}``."""
    out: dict[str, Any] = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in (base or {}).items()}
    for path, value in values.items():
        if path.startswith("tree."):
            continue
        section, dot, field = path.partition(".")
        if dot:
            out.setdefault(section, {})
            out[section][field] = value
        else:
            out[path] = value
    return out


def label(values: Mapping[str, Any]) -> str:
    """A file-name-safe name for a set of values (``default`` for none): ``grasp.stop_force=6``."""
    if not values:
        return "default"
    bits = []
    for path, value in sorted(values.items()):
        v = f"{value:.10g}" if isinstance(value, float) else str(value)
        bits.append(f"{path}={v}")
    text = ",".join(bits)
    return "".join(c if c.isalnum() or c in "=.,_-+" else "_" for c in text)


def set_tree_params(task, values: Mapping[str, Any]) -> None:
    """Set the ``tree.TYPE.PARAM`` values of ``values`` on every node of that type in ``task``'s tree (sub-trees
    included), each checked as the task file's would be; a ConfigError for a type the tree lacks."""
    for path, value in values.items():
        if not path.startswith("tree."):
            continue
        _, type_name, param = path.split(".")
        nodes = [n for n in task.tree.walk() if n.type.name == type_name]
        if not nodes:
            raise ConfigError(f"factor {path}: the tree {task.path} has no {type_name} node")
        spec = nodes[0].type.params.get(param)
        if spec is None:
            raise ConfigError(f"factor {path}: {type_name} has no parameter {param!r} (it has: "
                              f"{', '.join(nodes[0].type.params)})")
        problem = spec.problem(value)
        if problem:
            raise ConfigError(f"factor {path}: {value!r} {problem}")
        for n in nodes:
            n.params[param] = value
