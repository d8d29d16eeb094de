"""Plain, atomic files: JSON, CSV and ``.npz`` checkpoints (never pickle).

Every writer goes to a temporary file in the same directory and ``os.replace``s it over
the target, so a killed process leaves either the old file or the new one, never half.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np


def _atomic_write_bytes(path: Path, payload: bytes) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        fh.write(payload)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value)}")


def json_text(obj: Any, *, indent: int | None = 2) -> str:
    """``obj`` as JSON text, numpy scalars and arrays as numbers and lists."""
    return json.dumps(obj, indent=indent, default=_json_default, sort_keys=False) + "\n"


def write_json(path: Path, obj: Any) -> None:
    _atomic_write_bytes(path, json_text(obj).encode())


def read_json(path: Path) -> Any:
    return json.loads(Path(path).read_text())


def _csv_cell(value: Any) -> str:
    if isinstance(value, float | np.floating):
        return "nan" if math.isnan(value) else repr(float(value))
    return str(value)


def csv_value(text: str) -> Any:
    """A cell of ``read_csv`` as the number it was written from (``_csv_cell``: a float's
    repr reads back to the same float), or the text itself."""
    try:
        return int(text)
    except ValueError:
        try:
            return float(text)
        except ValueError:
            return text


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """Rows of dicts with one key set (the first row's order) as a CSV with a header."""
    CsvRows(path, rows).write()


class CsvRows:
    """A CSV file of rows with one key set (the first row's order), rewritten atomically at
    each ``append``; each row is formatted once (``write_csv`` of every row at every
    generation cost O(n^2): 2.2 s of a 200-generation legged minimal run)."""

    def __init__(self, path: Path, rows: Iterable[dict[str, Any]] = ()) -> None:
        self.path = Path(path)
        self.columns: list[str] | None = None
        self._lines: list[str] = []
        for row in rows:
            self._add(row)

    def _add(self, row: dict[str, Any]) -> None:
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        if self.columns is None:
            self.columns = list(row)
            writer.writerow(self.columns)
        writer.writerow([_csv_cell(row[c]) for c in self.columns])
        self._lines.append(buffer.getvalue())

    def append(self, row: dict[str, Any]) -> None:
        """Add one row and rewrite the file."""
        self._add(row)
        self.write()

    def write(self) -> None:
        _atomic_write_bytes(self.path, "".join(self._lines).encode())


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """An uncompressed ``.npz`` written atomically; object arrays are refused (no pickle)."""
    for name, value in arrays.items():
        if np.asarray(value).dtype == object:
            raise TypeError(f"{name}: object arrays would need pickle")
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    _atomic_write_bytes(path, buffer.getvalue())


def read_npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}
