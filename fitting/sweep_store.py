"""A sweep's output folder, kept safe against loss and mixing.

- One folder, one sweep: `DIR/sweep_meta.json` records the configuration (`sweep_config`: the
  model's digest, the design variables, the design values' digest, the analysis and metrics
  options) and its sha256 fingerprint. A sweep of another configuration is refused there, with
  the keys that changed (`check_folder`); `chunk`, devices, plots and `[optimize]` are not part
  of it, since they do not change a row.
- Nothing truncated in place: a table is created, and a cut last line dropped, only through a
  temporary file in the same folder, flushed, fsynced and renamed over the old one
  (`os.replace`, atomic on POSIX); rows are then only appended (flushed and fsynced per chunk).
  A full disk or a kill leaves the old file whole.
- One writer per table: `DIR/.lock` (`DIR/.lock-<p>` for process p of a multi-process sweep)
  is created exclusively and holds "pid host"; a lock whose pid no longer runs on this host is
  taken over with a warning.
"""

import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import os
import pathlib
import re
import socket
import tempfile
import time
import warnings

import jax
import numpy as np

from jaxmbd import ModelError

META_NAME = "sweep_meta.json"
FORMAT = 1
_LONG = 8  # numeric sequences longer than this (motion samples, tracking data) are stored as digests
_EMPTY_LOCK_AGE_S = 60.0  # a lock file without a pid younger than this belongs to a writer starting now


# files ----------------------------------------------------------------------------------------------
@contextlib.contextmanager
def replacing(path):
    """A temporary path in `path`'s folder that replaces `path` (`os.replace`) when the block
    ends without an error; on an error it is removed and `path` is left as it was."""
    path = pathlib.Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, path.stat().st_mode & 0o777 if path.exists() else 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write(path, text):
    """Write `text` to `path` through a flushed, fsynced temporary file renamed over it."""
    with replacing(path) as tmp, open(tmp, "w", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


def csv_line(row) -> str:
    """One CSV line (with its "\\r\\n") as `csv.writer` writes it."""
    buffer = io.StringIO()
    csv.writer(buffer).writerow(row)
    return buffer.getvalue()


# the configuration ----------------------------------------------------------------------------------
def _digest(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(p if isinstance(p, bytes) else str(p).encode())
    return h.hexdigest()


def model_digest(model) -> str:
    """sha256 of a model's structure and every leaf's dtype, shape and bytes."""
    leaves, treedef = jax.tree_util.tree_flatten(model)
    parts = [re.sub(r" at 0x[0-9a-f]+", "", str(treedef))]  # a static callable's address varies
    for x in leaves:
        a = np.asarray(x)
        parts += [a.dtype.str, a.shape, a.tobytes()] if a.dtype != object else [repr(x)]
    return _digest(*parts)


def _canonical(x):
    """JSON-ready and exact: dataclasses as dicts, numbers as float, long numeric sequences as digests."""
    if dataclasses.is_dataclass(x):
        return {f.name: _canonical(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, (list, tuple, np.ndarray)):
        if len(x) > _LONG and all(isinstance(v, (int, float, np.number)) for v in x):
            a = np.asarray(x, float)
            return {"n": len(a), "sha256": _digest(a.tobytes())}
        return [_canonical(v) for v in x]
    if isinstance(x, (bool, str)) or x is None:
        return x
    if isinstance(x, (int, float, np.number)):
        return float(x)
    return repr(x)


def sweep_config(model, design, values, analysis, metrics) -> dict:
    """The canonical configuration of a sweep (what its rows depend on), JSON-ready."""
    values = np.ascontiguousarray(values, float)
    return {
        "model": model_digest(model),
        "design": [_canonical(v) for v in design.variables],
        "values": {"n": len(values), "sha256": _digest(values.shape, values.tobytes())},
        "analysis": _canonical(analysis),
        "metrics": _canonical(metrics),
    }


def fingerprint(config) -> str:
    """sha256 of the canonical JSON of a `sweep_config`."""
    return _digest(json.dumps(config, sort_keys=True, separators=(",", ":")))


def _flat(x, key=""):
    if isinstance(x, dict) and "sha256" not in x:
        return {k: v for name, item in x.items() for k, v in _flat(item, f"{key}.{name}" if key else name).items()}
    if isinstance(x, list):
        return {k: v for i, item in enumerate(x) for k, v in _flat(item, f"{key}[{i}]").items()}
    return {key: x}


_ABSENT = object()


def _shown(v):
    if isinstance(v, dict):
        return f"{int(v['n'])} values (sha256 {v['sha256'][:10]})"
    if isinstance(v, str) and re.fullmatch(r"[0-9a-f]{64}", v):
        return f"sha256 {v[:10]}"
    return "(absent)" if v is _ABSENT else repr(v)


def changes(old, new, most=6) -> str:
    """What differs between two `sweep_config`s, as "key: old -> new; ..." (dotted keys)."""
    a, b = _flat(old), _flat(new)
    keys = [k for k in dict.fromkeys([*a, *b]) if json.dumps(a.get(k)) != json.dumps(b.get(k)) or (k in a) != (k in b)]
    text = "; ".join(f"{k}: {_shown(a.get(k, _ABSENT))} -> {_shown(b.get(k, _ABSENT))}" for k in keys[:most])
    more = f"; and {len(keys) - most} more" if len(keys) > most else ""
    return (text + more) or "the configuration's fingerprint differs"


# the folder's record ---------------------------------------------------------------------------------
def read_meta(out):
    """The folder's `sweep_meta.json` as a dict, or None where there is none."""
    path = pathlib.Path(out) / META_NAME
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (ValueError, UnicodeDecodeError) as e:
        raise ModelError(f"{path}: not a sweep record ({e}); use another --out or delete the folder") from None
    if not isinstance(meta, dict) or "fingerprint" not in meta:
        raise ModelError(f"{path}: not a sweep record (no fingerprint); use another --out or delete the folder")
    return meta


def tables(out) -> list:
    """The sweep tables in a folder: sweep.csv and the per-process sweep-<p>.csv."""
    out = pathlib.Path(out)
    return [p for p in [out / "sweep.csv", *sorted(out.glob("sweep-*.csv"))] if p.is_file()]


def check_folder(out, config, columns, resume):
    """Refuse `out` where it holds a sweep of another configuration (or a table of unknown
    origin), then record `config` in `out`/sweep_meta.json. **Raises** `ModelError` naming the
    configuration keys that changed."""
    out = pathlib.Path(out)
    meta, found = read_meta(out), tables(out)
    if meta is None and found:
        raise ModelError(f"{out} holds {found[0].name} but no {META_NAME}, so the configuration that wrote it is "
                         "unknown; use another --out or delete the folder")
    if meta is not None and found and meta["fingerprint"] != fingerprint(config):
        what = changes(meta.get("config", {}), config)
        if resume:
            raise ModelError(f"{out}: cannot resume, the configuration changed ({what}); use another --out, "
                             "or delete the folder to start over")
        raise ModelError(f"{out} already holds a sweep of another configuration ({what}); use another --out "
                         "or delete the folder")
    if meta is None or meta["fingerprint"] != fingerprint(config) or meta.get("columns") != list(columns):
        record = {"format": FORMAT, "fingerprint": fingerprint(config), "columns": list(columns), "config": config}
        atomic_write(out / META_NAME, json.dumps(record, indent=1, sort_keys=True) + "\n")


def check_recorded(out, config, what):
    """Refuse to use the table in `out` unless it was written by the configuration `config`."""
    meta = read_meta(out)
    if meta is None:
        raise ModelError(f"{what}: {out} has no {META_NAME}; run the sweep there first")
    if meta["fingerprint"] != fingerprint(config):
        raise ModelError(f"{what}: the sweep in {out} has another configuration ({changes(meta.get('config', {}), config)})")


# tables --------------------------------------------------------------------------------------------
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
    atomic_write(path, csv_line(columns) + "".join(rows.values()))
    return set(rows)


def append_rows(handle, rows):
    """Append CSV rows to an open table and make them durable (flush, fsync)."""
    csv.writer(handle).writerows(rows)
    handle.flush()
    os.fsync(handle.fileno())


# the lock ------------------------------------------------------------------------------------------
def _alive(pid) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _holder(path):
    """Who holds the lock at `path` ("pid P on HOST"), or None once a stale lock is removed."""
    try:
        text, age = path.read_text().split(), time.time() - path.stat().st_mtime
    except FileNotFoundError:
        return None  # released meanwhile
    if len(text) != 2 or not text[0].isdigit():
        if age < _EMPTY_LOCK_AGE_S:
            return "a writer starting now"
        pid, host = None, socket.gethostname()
    else:
        pid, host = int(text[0]), text[1]
        if host != socket.gethostname() or _alive(pid):
            return f"pid {pid} on {host}"
    warnings.warn(f"{path}: taking over the stale lock of pid {pid} on {host} (not running)", stacklevel=4)
    path.unlink(missing_ok=True)
    return None


@contextlib.contextmanager
def locked(out, name=".lock"):
    """Hold the exclusive lock file `out`/`name` (pid and host inside) for the block.

    **Raises** `ModelError` when a live process holds it."""
    path = pathlib.Path(out) / name
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = _holder(path)
            if holder is not None:
                raise ModelError(f"{path.parent}: another sweep ({holder}) is writing this folder; wait for it, "
                                 f"or use another --out (delete {path} if no such sweep runs)") from None
            continue
        with os.fdopen(fd, "w") as f:
            f.write(f"{os.getpid()} {socket.gethostname()}\n")
        break
    else:
        raise ModelError(f"{path}: could not take the lock; other writers keep taking it")
    try:
        yield
    finally:
        path.unlink(missing_ok=True)
