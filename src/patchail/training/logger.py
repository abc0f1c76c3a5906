"""CSV and TensorBoard logging for a run directory, consistent across resumes."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any


class CSVLog:
    """Append-only CSV whose columns are fixed by its first row.

    On resume, :meth:`truncate_after` drops rows newer than the checkpoint so the file never
    holds rows of work that was lost and is about to be redone.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.columns: list[str] | None = None
        if self.path.exists() and self.path.stat().st_size > 0:
            with open(self.path, newline="") as fh:
                header = next(csv.reader(fh), None)
            self.columns = header

    def write(self, row: dict[str, Any]) -> None:
        new = self.columns is None
        if new:
            self.columns = list(row)
        with open(self.path, "a", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=self.columns, extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerow({k: _fmt(row.get(k, "")) for k in self.columns})
            fh.flush()
            os.fsync(fh.fileno())

    def rows(self) -> list[dict[str, str]]:
        if not self.path.exists():
            return []
        with open(self.path, newline="") as fh:
            return list(csv.DictReader(fh))

    def truncate_after(self, frame: int) -> None:
        """Keep only rows with ``frame <= frame`` (rewritten atomically)."""
        if self.columns is None:
            return
        kept = [r for r in self.rows() if r.get("frame", "") != "" and int(float(r["frame"])) <= frame]
        tmp = self.path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=self.columns)
            writer.writeheader()
            writer.writerows(kept)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, self.path)


def _fmt(value: Any) -> Any:
    if isinstance(value, float):
        return f"{value:.6g}"
    return value
