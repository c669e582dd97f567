"""The simulated demo (python -m bedtask_drivers.sim.demo): its default seed shows the task working."""

import pytest

from bedtask_drivers.sim import demo


@pytest.mark.slow
def test_the_default_seed_shows_a_pull_that_holds_and_covers_more(tmp_path, capsys):
    assert demo.main(["--out", str(tmp_path), "--robots", "hsr", "--blankets", "white"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines() if line.startswith("hsr ")]
    assert len(rows) == 1
    for row in rows:
        assert row[-3] == "success", row  # the first pull held: no slip, nothing tried again
        before, after = float(row[3]), float(row[6].rstrip("%"))
        assert after > before + 10, row
    assert (tmp_path / "hsr_white_sheet.png").is_file()
