"""The training log: its columns come from the first row, and a value not known in every iteration keeps its
column."""

from __future__ import annotations

import math

from mhc.train.logger import CSV_NAME, TrainLogger, read_progress


def test_a_column_whose_first_value_is_nan_stays_in_the_log(tmp_path):
    """An iteration where no episode ended has NaN episode statistics: the first row still names their columns
    (an empty cell), so later iterations' values are written; text and flags are not columns."""
    logger = TrainLogger(tmp_path, tensorboard=False)
    logger.log(1, {"samples": 10, "fall_rate": math.nan, "note": "text", "flag": True})
    logger.log(2, {"samples": 20, "fall_rate": 0.25, "later": 1.0})
    logger.close()
    lines = (tmp_path / CSV_NAME).read_text().splitlines()
    assert lines == ["iteration,samples,fall_rate", "1,10,", "2,20,0.25"]
    progress = read_progress(tmp_path)
    assert math.isnan(progress["fall_rate"][0]) and progress["fall_rate"][1] == 0.25
