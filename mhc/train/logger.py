"""Per-iteration scalars to a CSV (progress.csv) and TensorBoard event files (tb/) in the run folder.

The CSV's columns are those of the first row, and a row with a new scalar adds its column (the file rewritten,
earlier rows with empty cells); a resumed run appends to it, after dropping rows past the checkpoint it resumed
from, so the file always matches the checkpointed run.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

CSV_NAME = "progress.csv"


class TrainLogger:
    """Writes one row of scalars per iteration."""

    def __init__(self, run_dir: Path, resume_iteration: int | None = None, tensorboard: bool = True):
        self.path = Path(run_dir) / CSV_NAME
        self.columns: list[str] | None = None
        if resume_iteration is not None and self.path.is_file():
            self._truncate(resume_iteration)
        elif self.path.exists():
            self.path.unlink()
        self.writer = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter  # needs the tensorboard package (a dependency)

            self.writer = SummaryWriter(str(Path(run_dir) / "tb"), purge_step=resume_iteration)

    def _read_rows(self) -> list[dict]:
        with self.path.open(newline="") as f:
            return list(csv.DictReader(f))

    def _rewrite(self, rows: list[dict]) -> None:
        """The CSV as rows under self.columns, written to a temporary file and renamed over it."""
        tmp = self.path.with_suffix(".tmp")
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, self.columns, restval="")
            writer.writeheader()
            writer.writerows(rows)
        tmp.replace(self.path)

    def _truncate(self, iteration: int) -> None:
        rows = self._read_rows()
        if not rows:
            return
        self.columns = list(rows[0])
        self._rewrite([r for r in rows if int(float(r["iteration"])) <= iteration])

    def log(self, iteration: int, scalars: dict) -> None:
        """One row: the numbers among scalars, NaN and infinities as empty cells (a value not known in every
        iteration, such as the episode statistics where no episode ended, keeps its column)."""
        row = {"iteration": iteration, **{k: v for k, v in scalars.items() if _is_scalar(v)}}
        new = self.columns is None
        if new:
            self.columns = list(row)
        elif any(k not in self.columns for k in row):  # a scalar first seen now: its column, empty above
            rows = self._read_rows()
            self.columns += [k for k in row if k not in self.columns]
            self._rewrite(rows)
        with self.path.open("a", newline="") as f:
            writer = csv.DictWriter(f, self.columns)
            if new:
                writer.writeheader()
            writer.writerow({k: row[k] if _is_number(row.get(k)) else "" for k in self.columns})
        if self.writer is not None:
            for key, value in row.items():
                if key != "iteration" and _is_number(value):
                    self.writer.add_scalar(key, value, iteration)
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _is_scalar(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return _is_scalar(v) and math.isfinite(float(v))


def read_progress(run_dir: Path) -> dict[str, list[float]]:
    """The CSV as columns of floats (empty cells skipped as NaN)."""
    path = Path(run_dir) / CSV_NAME
    if not path.is_file():
        raise ValueError(f"{path}: no training log (is {run_dir} a run folder?)")
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path}: the training log has no rows yet")
    return {k: [float(r[k]) if r[k] not in ("", None) else math.nan for r in rows] for k in rows[0]}
