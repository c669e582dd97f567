"""The ``bedtask`` command line's public parser (:func:`bedtask.cli.build_parser`, which ``bedtask reproduce``
checks its stage options with) and its commands."""

import subprocess
import sys

import pytest

from bedtask.cli import COMMANDS, build_parser, main, plugin_commands


def test_every_command_has_its_arguments_and_its_function():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")  # argparse keeps its sub-parsers there
    assert set(sub.choices) == set(COMMANDS) | set(plugin_commands())
    args = parser.parse_args(["run", "trees/bed_making.yaml", "--rollouts", "3", "--driver", "stub"])
    assert (args.command, args.rollouts, args.driver, args.workers) == ("run", 3, "stub", None)
    args = parser.parse_args(["train", "--data", "a:3", "b:1", "--kinds", "grasp"])
    assert args.data == ["a:3", "b:1"] and args.kinds == "grasp" and args.steps == 3000


def test_a_usage_error_is_one_line_and_status_2(capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["run", "x.yaml", "--rollouts", "many"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and err == ["bedtask run: error: argument --rollouts: invalid int value: 'many' "
                                           "(see bedtask run --help)"]
    assert main([]) == 2


def test_python_m_bedtask_cli_runs_the_command():
    r = subprocess.run([sys.executable, "-m", "bedtask.cli", "validate", "trees/bed_making.yaml"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("trees/bed_making.yaml: ok ("), r.stdout + r.stderr
