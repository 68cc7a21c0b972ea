"""The run-folder helpers both training loops use: the CSV log and the checkpoint timer."""

import csv

from cbil_taichi.progress import progress_bar
from cbil_taichi.rundir import CheckpointTimer, CsvLog


def _rows(path):
    return list(csv.reader(path.open()))


def test_log_takes_extra_fields_from_the_first_row_and_cuts_back_on_resume(tmp_path):
    log = CsvLog(tmp_path / "log.csv", ["update", "reward"], extra=True)
    for update in range(1, 5):
        log.write({"update": update, "reward": 0.5 * update, "zeta": 1.0, "alpha": float(update)})
    rows = _rows(tmp_path / "log.csv")
    assert rows[0] == ["update", "reward", "alpha", "zeta"]
    assert [r[0] for r in rows[1:]] == ["1", "2", "3", "4"]
    resumed = CsvLog(tmp_path / "log.csv", ["update", "reward"], extra=True)
    resumed.truncate("update", 2)
    resumed.write({"update": 3, "reward": 9.0, "zeta": 2.0})   # a key missing -> nan
    rows = _rows(tmp_path / "log.csv")
    assert [r[0] for r in rows[1:]] == ["1", "2", "3"]
    assert rows[-1] == ["3", "9", "nan", "2"]


def test_fixed_log_writes_its_header_at_start(tmp_path):
    log = CsvLog(tmp_path / "log.csv", ["epoch", "step"])
    log.start()
    assert _rows(tmp_path / "log.csv") == [["epoch", "step"]]
    log.write({"epoch": 1, "step": 10})
    log.truncate("step", 5)
    assert _rows(tmp_path / "log.csv") == [["epoch", "step"]]


def test_timer_and_a_silent_bar():
    timer = CheckpointTimer(0.0)
    assert timer.due()
    assert not CheckpointTimer(3600.0).due()
    bar = progress_bar(10, enabled=False)
    bar.update(10)
    bar.close()
