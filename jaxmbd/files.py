"""Files written whole or not at all: text, bytes, CSV tables and figures, and the one figure helper.

Every writer here fills a temporary file `.NAME.*.tmp` in the target's folder, flushes and
fsyncs it, renames it over the target (`os.replace`, atomic on POSIX) and fsyncs the folder. An
error or a kill midway leaves the previous file as it was; an error also removes the temporary
(a kill -9 may leave one, which nothing reads). A replaced file keeps its permission bits; a new
one gets those of `open(path, "w")` (0o666 less the umask).

This module sits in the engine layer, the lowest one that writes files (`Solution.to_csv` and
the `jaxmbd simulate`/`kinematics` command line), so that the data readers, biomechanics,
fitting and sweep layers above use the same writers. It is a top-level module importing nothing
of jaxmbd, not part of `jaxmbd.io`: that package's `__init__` loads the model-file reader, which
needs the model builder, which `Solution` (and so this module's first user) is loaded before.
Figures are `matplotlib.figure.Figure` objects (`figure`), never pyplot: writing one neither
selects nor changes the caller's matplotlib backend.
"""

import contextlib
import csv
import io
import os
import pathlib
import secrets
from collections.abc import Iterable, Iterator
from typing import IO, Any


@contextlib.contextmanager
def replacing(path) -> Iterator[pathlib.Path]:
    """A new, empty temporary file in `path`'s folder for the block to fill; it replaces `path`
    when the block ends without an error, else it is removed and `path` is left as it was."""
    path = pathlib.Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))  # mode as open() gives, less the umask
    try:
        yield tmp
        if path.exists():
            os.chmod(tmp, path.stat().st_mode & 0o7777)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _sync_folder(path.parent)


def _sync_folder(folder):
    """Make a rename in `folder` durable (POSIX; a no-op where folders cannot be opened)."""
    if hasattr(os, "O_DIRECTORY"):
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def open_atomic(path, mode: str = "w", **options: Any) -> Iterator[IO[Any]]:
    """An open file ("w" text, "wb" bytes; `options` to `open`, e.g. newline="") for the block
    to write; flushed, fsynced and put in place of `path` when the block ends without an error,
    else removed, leaving `path` as it was."""
    if mode not in ("w", "wb"):
        raise ValueError(f"open_atomic: mode must be 'w' or 'wb', got {mode!r}")
    with replacing(path) as tmp, open(tmp, mode, **options) as f:
        yield f
        f.flush()
        os.fsync(f.fileno())


def write_atomic(path, data: str | bytes | bytearray):
    """Write `path` whole or not at all: `data` as text (UTF-8) or bytes."""
    with open_atomic(path, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)


def csv_line(row, lineterminator: str = "\r\n") -> str:
    """One CSV line as `csv.writer` writes it (with its line terminator)."""
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator=lineterminator).writerow(row)
    return buffer.getvalue()


def write_csv(path, header, rows: Iterable, lineterminator: str = "\r\n"):
    """Write a CSV table atomically: `header` (ncol,) then `rows` (each ncol cells, written as
    `csv.writer` writes them: give floats as `repr` strings to keep every digit). Rows may be
    a generator; one that raises midway leaves the previous file as it was."""
    with open_atomic(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator=lineterminator)
        writer.writerow(header)
        writer.writerows(rows)


def append_rows(handle, rows: Iterable):
    """Append CSV rows (`csv.writer`'s format) to an open file and make them durable (flush, fsync)."""
    csv.writer(handle).writerows(rows)
    handle.flush()
    os.fsync(handle.fileno())


def figure(figsize: tuple[float, float], *subplots: Any, **options: Any):
    """(Figure, axes): a `matplotlib.figure.Figure` of `figsize` inches and `fig.subplots(*subplots,
    **options)` (one Axes by default); no pyplot, so the caller's backend is left alone."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*subplots, **options)


def save_figure(fig, path, **options: Any):
    """Save `fig` to `path` atomically, in the format of the file's suffix (PNG for ".png");
    `options` go to `Figure.savefig` (e.g. dpi)."""
    path = pathlib.Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    with open_atomic(path, "wb") as f:
        fig.savefig(f, format=fmt, **options)
