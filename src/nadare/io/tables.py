"""CSV tables written a row at a time and flushed, so a killed run keeps its rows."""

from __future__ import annotations

import csv
from pathlib import Path


class CsvTable:
    def __init__(self, path: Path, columns: list[str], append: bool = False) -> None:
        self.path = Path(path)
        self.columns = columns
        exists = append and self.path.exists()
        self._file = open(self.path, "a" if exists else "w", newline="")
        self._writer = csv.writer(self._file)
        if not exists:
            self._writer.writerow(columns)
            self._file.flush()

    def write(self, row: dict) -> None:
        self._writer.writerow([_fmt(row.get(c, "")) for c in self.columns])
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def _fmt(value) -> str:
    if isinstance(value, float):  # np.float64 too: repr of the plain float
        return repr(float(value))
    return str(value)


def truncate_after_step(path: Path, step: int) -> None:
    """Drop rows whose ``step`` column exceeds ``step`` (used when resuming)."""
    path = Path(path)
    if not path.exists():
        return
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return
    head, body = rows[0], rows[1:]
    col = head.index("step")
    kept = [r for r in body if r and int(float(r[col])) <= step]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(head)
        w.writerows(kept)


def read_table(path: Path) -> dict[str, list[float]]:
    """Columns of a numeric CSV table as lists of floats."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    out: dict[str, list[float]] = {h: [] for h in head}
    for r in rows[1:]:
        for h, v in zip(head, r, strict=True):
            out[h].append(float(v) if v not in ("", "nan") else float("nan"))
    return out
