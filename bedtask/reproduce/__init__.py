"""``bedtask reproduce``: the paper's experiments rerun in simulation, reported beside the paper's numbers.

:mod:`.plan` (the experiments as resumable stages, on the Ray engine of :mod:`bedtask.run.parallel`),
:mod:`.paper` (the paper's numbers and the measured causes of differences), :mod:`.stats` (bootstrap
intervals, Mann-Whitney U, the paired test, verdicts), :mod:`.report` (the Markdown report and its plots),
:mod:`.cli` (the command).
"""
