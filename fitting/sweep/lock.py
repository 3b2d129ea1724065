"""One writer per sweep folder: an exclusive lock file holding "pid host".

`locked(out)` creates `out`/.lock (`.lock-<p>` for process p of a multi-process sweep) with
O_EXCL for the block; a lock whose pid no longer runs on this host is taken over with a warning.
"""

import contextlib
import os
import pathlib
import socket
import time
import warnings

from jaxmbd import ModelError

_EMPTY_LOCK_AGE_S = 60.0  # a lock file without a pid younger than this belongs to a writer starting now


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
