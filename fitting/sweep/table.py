"""The sweep table, sweep.csv: one CSV row per design, read, resumed and appended to.

Columns: `index`, the design values, the metrics (`metric_units`), `status`, `status_message`,
`t_fail_s`; numbers written by `repr` (every float64 digit). Rows are only appended, each chunk
flushed and fsynced; a table is created, or a cut last line dropped, only by an atomic rewrite
(`jaxmbd.files`), so a kill or a full disk leaves the rows already written whole.
"""

import csv
import pathlib
import warnings

import numpy as np

from jaxmbd import ModelError
from jaxmbd.files import csv_line, replacing, write_atomic

CSV_NAME, UNITS_NAME = "sweep.csv", "units.json"


def read_table(path) -> dict:
    """A sweep CSV as {column: array} (numbers as float, status as int, messages as str), by index;
    a last line cut by an interruption (no newline) is left out."""
    with open(path, newline="") as f:
        lines = f.read().splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]
    rows = list(csv.DictReader(lines))
    rows.sort(key=lambda r: int(r["index"]))
    table = {}
    for key in (rows[0].keys() if rows else ()):
        values = [r[key] for r in rows]
        if key in ("index", "status"):
            table[key] = np.array(values, int)
        elif key == "status_message":
            table[key] = np.array(values, str)
        else:
            table[key] = np.array(values, float)
    return table


def tables(out) -> list:
    """The sweep tables in a folder: sweep.csv and the per-process sweep-<p>.csv."""
    out = pathlib.Path(out)
    return [p for p in [out / CSV_NAME, *sorted(out.glob("sweep-*.csv"))] if p.is_file()]


def _read_lines(path):
    with open(path, newline="") as f:
        return f.read().splitlines(keepends=True)


def complete_rows(path, columns, indices) -> dict:
    """{index: line} of the complete rows of a table. A last line without its newline (cut by
    an interruption) is left out; any other line that is not a row of design in `indices` (a
    range), or a repeated index, is refused with its line number."""
    lines = _read_lines(path)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]
    if not lines:
        return {}
    if next(csv.reader(lines[:1])) != list(columns):
        raise ModelError(f"{path}: its columns differ from this sweep's; use another --out or delete the folder")
    rows = {}
    for number, (line, row) in enumerate(zip(lines[1:], csv.reader(lines[1:])), start=2):
        index = int(row[0]) if row and row[0].isdigit() else None
        if len(row) != len(columns) or index not in indices or index in rows:
            raise ModelError(f"{path}: line {number} is not a new complete row of this sweep ({line.strip()[:60]!r}); "
                             "fix the line or delete the folder")
        rows[index] = line
    return rows


def start_table(path, columns, resume, indices) -> set:
    """Make `path` ready for appending and return the indices of the designs it already has:
    with `resume` and an existing table its complete rows (a cut last line dropped by a
    rewrite through a temporary file), else a fresh table holding the header only."""
    path = pathlib.Path(path)
    if resume and path.is_file():
        lines = _read_lines(path)
        rows = complete_rows(path, columns, indices)
        if lines and lines[-1].endswith("\n"):
            return set(rows)  # every line a complete row (else refused): append as it is
        if lines:
            warnings.warn(f"{path}: dropping its last, cut line (that design runs again)", stacklevel=3)
    else:
        rows = {}
    write_atomic(path, csv_line(columns) + "".join(rows.values()))  # the kept lines as they were
    return set(rows)


def write_parquet(table, path):
    """A Parquet copy of a `read_table` dict at `path`, written atomically; nothing without pyarrow."""
    try:
        import pyarrow as pa  # pyright: ignore[reportMissingImports]  # optional: no Parquet copy without it
        import pyarrow.parquet as pq  # pyright: ignore[reportMissingImports]  # (see above)
    except ImportError:
        return
    with replacing(path) as tmp:
        pq.write_table(pa.table({k: np.asarray(v) for k, v in table.items()}), tmp)
