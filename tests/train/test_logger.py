"""The training log: its columns come from the first row, a value not known in every iteration keeps its column,
and a scalar first seen later gets one."""

from __future__ import annotations

import math

from mhc.train.logger import CSV_NAME, TrainLogger, read_progress


def test_a_column_whose_first_value_is_nan_stays_in_the_log(tmp_path):
    """An iteration where no episode ended has NaN episode statistics: the first row still names their columns
    (an empty cell), so later iterations' values are written; text and flags are not columns; a scalar first seen
    in the second row gets its column, empty in the first."""
    logger = TrainLogger(tmp_path, tensorboard=False)
    logger.log(1, {"samples": 10, "fall_rate": math.nan, "note": "text", "flag": True})
    logger.log(2, {"samples": 20, "fall_rate": 0.25, "later": 1.0})
    logger.close()
    lines = (tmp_path / CSV_NAME).read_text().splitlines()
    assert lines == ["iteration,samples,fall_rate,later", "1,10,,", "2,20,0.25,1.0"]
    progress = read_progress(tmp_path)
    assert math.isnan(progress["fall_rate"][0]) and progress["fall_rate"][1] == 0.25


def test_a_scalar_first_seen_in_a_later_row_gets_its_column(tmp_path):
    """Earlier rows get an empty cell in it, and a resumed run's truncation keeps it."""
    logger = TrainLogger(tmp_path, tensorboard=False)
    logger.log(1, {"samples": 10})
    logger.log(2, {"samples": 20, "fall_rate": 0.5})
    logger.log(3, {"samples": 30})
    logger.close()
    assert (tmp_path / CSV_NAME).read_text().splitlines() == ["iteration,samples,fall_rate", "1,10,", "2,20,0.5",
                                                              "3,30,"]  # fmt: skip
    TrainLogger(tmp_path, resume_iteration=2, tensorboard=False).close()
    assert (tmp_path / CSV_NAME).read_text().splitlines() == ["iteration,samples,fall_rate", "1,10,", "2,20,0.5"]
