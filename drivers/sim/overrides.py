"""The simulation's settings given as plain mappings (a task file's ``run: drivers: sim-hsr: {...}``, or the
parameters ``bedtask causes`` and ``bedtask calibrate`` vary), turned into the dataclasses the simulated robots take.

A simulated robot (``sim-hsr``, ``sim-fetch``) accepts, besides the dataclasses themselves:

* ``physics: {FIELD: VALUE}`` — fields of :class:`~bedtask_drivers.sim.config.PhysicsConfig` (e.g. ``sheet_friction``,
  ``pinch_vertices``, ``pinch_solref``, ``head_pin``);
* ``grasp: {FIELD: VALUE}`` — fields of :class:`~bedtask_drivers.sim.config.GraspModel` (``stop_force``, ``slip_prob``,
  ``lift_height``, ``pull_speed``, ...);
* ``sensor: {FIELD: VALUE}`` — fields of :class:`~bedtask_drivers.sim.sensor.DepthSensorModel`;
* ``robot: {FIELD: VALUE}`` — fields of the robot's :class:`~bedtask_drivers.sim.robots.RobotSpec` (the head
  camera's pose: ``camera_height``, ``camera_standoff``, ``look_at_y``; the base noise; the reach);
* ``material: {FIELD: VALUE}`` — fields of the blanket preset (:class:`~bedtask_drivers.sim.blankets.BlanketPreset`:
  ``mass``, ``young``, ``thickness``, ``friction``, ``damping``, ...), changed on whichever preset ``blanket`` names.

Fields not given keep their defaults, so an empty mapping (or none) is the default simulation, bit for bit.
An unknown field or a value of the wrong kind is a :class:`~bedtask.errors.ConfigError` of one line naming it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from bedtask.errors import ConfigError

from .blankets import BlanketPreset, get_blanket
from .config import GraspModel, PhysicsConfig
from .sensor import DepthSensorModel

#: the driver parameters this module reads, and the dataclass each one fills
SECTIONS: dict[str, type] = {"physics": PhysicsConfig, "grasp": GraspModel, "sensor": DepthSensorModel}
#: fields that no mapping may set: a preset's name (``blanket`` names the preset) and the robot's name
FIXED = {"material": ("name",), "robot": ("name", "sensor", "move_time", "grasp_time")}


def _kind_ok(default: Any, value: Any) -> bool:
    """Whether ``value`` may replace a field whose default is ``default`` (a number for a number, a bool for a
    bool, a string for a string, a sequence of the same length for a tuple)."""
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int | float):
        return isinstance(value, int | float) and not isinstance(value, bool) and (
            not isinstance(default, int) or isinstance(default, float) or float(value).is_integer())
    if isinstance(default, str):
        return isinstance(value, str)
    if isinstance(default, tuple):
        return isinstance(value, list | tuple) and len(value) == len(default)
    return True


def changes(section: str, cls: type, given: Any, base: Any = None) -> dict:
    """The checked field changes ``given`` (a mapping) of dataclass ``cls``, as the driver parameter
    ``section`` names them; values of int fields become ints and tuples tuples."""
    if not isinstance(given, Mapping):
        raise ConfigError(f"driver parameter {section!r} must be a mapping of {cls.__name__} fields, got "
                          f"{type(given).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in FIXED.get(section, ())}
    base = base if base is not None else cls()
    out = {}
    for key, value in given.items():
        if key not in fields:
            raise ConfigError(f"driver parameter {section!r}: {cls.__name__} has no field {key!r} (fields: "
                              f"{', '.join(fields)})")
        default = getattr(base, key)
        if not _kind_ok(default, value):
            raise ConfigError(f"driver parameter {section}.{key}: {value!r} is not of the kind of its default "
                              f"{default!r}")
        if isinstance(default, tuple):
            value = tuple(value)
        elif isinstance(default, int) and not isinstance(default, bool):
            value = int(value)
        elif isinstance(default, float):
            value = float(value)
        out[key] = value
    return out


def coerce(kwargs: dict) -> dict:
    """``kwargs`` of a simulated robot with the mappings of :data:`SECTIONS` made into their dataclasses and
    ``material`` applied to the ``blanket`` preset (default ``white``); everything else as given."""
    out = dict(kwargs)
    for section, cls in SECTIONS.items():
        value = out.get(section)
        if value is not None and not isinstance(value, cls):
            out[section] = cls(**changes(section, cls, value))
    material = out.pop("material", None)
    if material:
        preset = get_blanket(out.get("blanket", "white"))
        out["blanket"] = preset.with_(**changes("material", BlanketPreset, material, preset))
    return out


def robot_spec(spec, given: Any):
    """The robot ``spec`` (a :class:`~bedtask_drivers.sim.robots.RobotSpec`) with the field changes ``given``
    (a mapping, or ``None`` for ``spec`` itself)."""
    if not given:
        return spec
    return dataclasses.replace(spec, **changes("robot", type(spec), given, spec))
