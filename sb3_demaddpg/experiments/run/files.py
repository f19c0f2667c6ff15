"""Atomic file I/O of the run folders: JSON written through a temporary file, CSV rows appended, cut back and read."""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    pass


def read_json(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    with path.open() as file:
        data = json.load(file)
    if not isinstance(data, dict):
        raise ValueError(f"{path} must hold a JSON object")
    return data


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w") as file:
        json.dump(data, file, indent=2, sort_keys=True)
        file.write("\n")
    os.replace(tmp, path)


def read_rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def write_rows(path: Path, columns: Sequence[str], rows: Iterable[Mapping[str, Any]], append: bool) -> None:
    """
    Append ``rows`` to the CSV ``path`` (its header first where it is new or empty), or write it anew through a
    temporary file, so that a process killed while writing leaves either the old file or the new one.
    """
    new = not append or not path.is_file() or path.stat().st_size == 0
    target = path.with_name(path.name + ".tmp") if not append else path
    with target.open("w" if not append else "a", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(columns), lineterminator="\n")
        if new:
            writer.writeheader()
        writer.writerows(rows)
        file.flush()
        os.fsync(file.fileno())
    if not append:
        os.replace(target, path)


def truncate_rows(path: Path, columns: Sequence[str], key: str, last: int) -> list[dict[str, str]]:
    """Keep the rows of ``path`` whose ``key`` is at most ``last``; return them."""
    rows = [row for row in read_rows(path) if int(row[key]) <= last]
    write_rows(path, columns, rows, append=False)
    return rows


def float_row(row: Mapping[str, Any]) -> dict[str, float]:
    return {key: float(value) for key, value in row.items()}
