"""Name -> factory registries: lazy imports, "did you mean", parameter errors."""

import pytest

from bedtask.errors import ConfigError
from bedtask.registry import DRIVERS, Registry, make_driver
from bedtask_drivers.stub import StubDriver


def test_known_drivers():
    assert {"sim-hsr", "sim-fetch", "stub"} <= set(DRIVERS.names())
    assert DRIVERS.names() == sorted(DRIVERS.names()) and "stub" in DRIVERS


def test_near_miss_suggests_the_close_name():
    with pytest.raises(ConfigError, match=r"unknown driver 'sim-hrs'; did you mean 'sim-hsr'\?") as info:
        make_driver("sim-hrs")
    assert "known: fetch, hsr, sim-fetch, sim-hsr, stub" in str(info.value)
    assert isinstance(info.value, ValueError)


def test_unknown_name_lists_known_names_without_a_wild_guess():
    with pytest.raises(ConfigError) as info:
        make_driver("quantum-teleporter")
    msg = str(info.value)
    assert "unknown driver 'quantum-teleporter'" in msg and "did you mean" not in msg
    for name in ("sim-hsr", "sim-fetch", "stub"):
        assert name in msg


def test_make_stub_driver_with_params():
    d = make_driver("stub")
    assert type(d) is StubDriver and d.name == "stub"
    d = make_driver("stub", outcomes=["miss"], grasp_polls=5)
    assert d.outcome_script == ["miss"] and d.grasp_polls == 5


def test_wrong_parameter_lists_accepted_ones():
    with pytest.raises(ConfigError, match=r"driver 'stub' has no parameter 'outcome' \(accepted: outcomes, ") as info:
        make_driver("stub", outcome=["miss"])
    assert "grasp_polls" in str(info.value) and "fail_observe" in str(info.value)


def test_bad_parameter_value_is_reported_by_the_factory():
    with pytest.raises(ConfigError, match="unknown grasp outcome 'win'"):
        make_driver("stub", outcomes=["win"])


def test_typeerror_inside_factory_is_not_masked():
    reg = Registry("thing")

    def factory(n=1):
        return len(n)  # a TypeError that has nothing to do with the parameter names

    reg.register("t", factory)
    with pytest.raises(TypeError, match="has no len"):
        reg.create("t", n=3)


def test_factory_without_parameters():
    reg = Registry("thing")
    reg.register("plain", lambda: 1)
    assert reg.create("plain") == 1
    with pytest.raises(ConfigError, match=r"thing 'plain' has no parameter 'x' \(accepted: none\)"):
        reg.create("plain", x=1)


def test_lazy_import_only_when_used_and_missing_module_is_config_error():
    reg = Registry("driver")
    reg.register("ghost", "bedtask_no_such_module:Ghost")  # registering imports nothing
    assert "ghost" in reg
    with pytest.raises(ConfigError, match="driver 'ghost' needs bedtask_no_such_module, which is not installed") \
            as info:
        reg.get("ghost")
    assert isinstance(info.value.__cause__, ModuleNotFoundError)


def test_missing_attribute_is_config_error():
    reg = Registry("driver")
    reg.register("typo", "bedtask_drivers.stub:StubDrvier")
    with pytest.raises(ConfigError, match="module 'bedtask_drivers.stub' has no attribute 'StubDrvier'"):
        reg.get("typo")


def test_lazy_entry_resolved_once():
    reg = Registry("driver")
    reg.register("stub", "bedtask_drivers.stub:StubDriver")
    assert reg.get("stub") is StubDriver
    assert reg._entries["stub"] is StubDriver  # cached: no second import lookup


def test_register_decorator_and_duplicates():
    reg = Registry("strategy")

    @reg.register("a")
    def make_a():
        return "a"

    assert reg.create("a") == "a" and reg.get("a") is make_a
    reg.register("a", make_a)  # the same object again is fine
    with pytest.raises(ConfigError, match="strategy 'a' is already registered"):
        reg.register("a", lambda: "other")
    assert list(reg) == ["a"]


def test_drivers_are_the_entry_points_of_their_group_loaded_only_when_used():
    import subprocess
    import sys

    code = ("import sys; from bedtask.registry import DRIVERS\n"
            "assert {'sim-hsr', 'sim-fetch', 'stub'} <= set(DRIVERS.names())\n"
            "assert 'bedtask_drivers.sim' not in sys.modules and 'mujoco' not in sys.modules\n"
            "DRIVERS.get('stub'); assert 'bedtask_drivers.stub' in sys.modules and 'mujoco' not in sys.modules\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_entry_point_group_and_registration_from_code():
    import importlib.metadata

    reg = Registry("driver", group="bedtask.drivers")
    assert "stub" in reg and isinstance(reg._entries["stub"], importlib.metadata.EntryPoint)
    assert reg.get("stub") is StubDriver
    reg.register("mine", StubDriver)  # a driver registered from code sits beside the plugins
    assert {"mine", "stub", "sim-hsr"} <= set(reg.names())
    with pytest.raises(ConfigError, match="driver 'stub' is already registered"):
        reg.register("stub", lambda: None)


def test_a_missing_extra_is_one_line_naming_it():
    reg = Registry("pick-point strategy")

    def needs_torch():
        raise ModuleNotFoundError("No module named 'torch'", name="torch")

    reg.register("learned", needs_torch)
    with pytest.raises(ConfigError, match=r"^pick-point strategy 'learned' needs torch, which is not installed: "
                                          r"pip install 'bedtask\[learning\]'$"):
        reg.create("learned")
    reg.register("sim", "mujoco_not_here_either:Sim")
    with pytest.raises(ConfigError, match="needs mujoco_not_here_either, which is not installed: No module"):
        reg.get("sim")
