"""Optimisers over a `ParameterSet`: Levenberg-Marquardt for least squares, optax for a scalar
loss. Both run their iterations on the host around jitted residual, Jacobian and gradient
functions, so that every iteration can show progress, write a checkpoint and be resumed.

The checkpoint, `out/checkpoint.json`, is one file written atomically after every iteration:
parameters, iteration, history, the optimiser's state (Levenberg-Marquardt damping, or the
optax state leaves) and stop status, under a sha256 checksum, with a fingerprint of the fit
(method, options, parameters with their transforms and priors, data) and the loss at a point it
holds. `resume=True` continues from it exactly where an uninterrupted fit would be, and raises
`CheckpointError` naming the file for a corrupt checkpoint, one of another fit (saying what
changed) or one whose loss at its point is not the loss now (the data or model changed). The
two-file checkpoints of earlier versions (checkpoint.json with optimizer_state.npz) are refused.
A non-finite or exploding loss stops the fit with status "diverged" and keeps the best point.
"""

import base64
import binascii
import collections
import hashlib
import json
import math
import os
import pathlib
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.typing import ArrayLike
from tqdm.auto import tqdm

import jaxmbd
from jaxmbd.files import write_atomic

from .params import ParameterSet, to_unconstrained, transform_bounds
from .result import FitResult
from .uncertainty import check_groups, uncertainty

CHECKPOINT = "checkpoint.json"
FORMAT, VERSION = "jaxmbd fit checkpoint", 2
# a loss this many times the best one counts as divergence
EXPLODING = 1e6
# relative difference of the loss at a checkpoint's point, now and when written, that means other data
LOSS_RTOL = 1e-8
# the fingerprint's data digest of a fit without data arguments (sha256 of nothing)
NO_DATA = hashlib.sha256().hexdigest()
# a transformed parameter this close to a bound of its transform (fraction of its scale) has its
# sensitivity, for the standard errors, taken this far inside the bound
SATURATED = 1e-9


class CheckpointError(ValueError):
    """A fit checkpoint cannot be resumed: unreadable, corrupt, or of another fit. The message
    names the file and what is wrong."""


def _fingerprint(params: ParameterSet, method: str, options: dict, data=()) -> dict:
    """What a checkpoint must match to be resumed: method, options, parameters, data arrays."""
    digest = hashlib.sha256()
    for leaf in jax.tree.leaves(data):
        a = np.ascontiguousarray(leaf)
        digest.update(f"{a.dtype.str}{a.shape}".encode() + a.tobytes())
    specs = [[p.label, p.path, p.transform, p.prior] for p in params.parameters]
    fingerprint = {"method": method, **options, "names": list(params.names), "parameters": specs,
                   "prior_weight": params.prior_weight, "total_mass": params.total_mass, "data_sha256": digest.hexdigest()}  # fmt: skip
    return json.loads(json.dumps(fingerprint, default=lambda v: np.asarray(v).tolist()))  # as read back from the file


def _sha256(payload: dict) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _save(out, payload: dict):
    """Write the checkpoint `payload` (fields `_FIELDS`) to folder `out`, atomically, under its checksum."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    document = {"format": FORMAT, "version": VERSION, "sha256": _sha256(payload), "payload": payload}
    write_atomic(out / CHECKPOINT, json.dumps(document))


def _clear(out):
    """Remove the checkpoint of an earlier fit in `out`, so that a resume never finds it."""
    if out is not None:
        (pathlib.Path(out) / CHECKPOINT).unlink(missing_ok=True)


# what a checkpoint's payload holds, with the types that `_read` checks
_FIELDS = {"fingerprint": dict, "iteration": int, "z": list, "history": list, "status": (str, type(None)),
          "message": (str, type(None)), "probe": dict, "solver": dict}  # fmt: skip


def _read(path: pathlib.Path) -> dict:
    """The payload of checkpoint `path`, with its format, checksum and fields checked."""
    try:
        document = json.loads(path.read_bytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path}: not a readable fit checkpoint ({e}); delete it or fit again without resuming") from None
    if isinstance(document, dict) and "format" not in document and "method" in document:
        raise CheckpointError(f"{path}: a two-file checkpoint of an earlier jaxmbd (no checksum, optimiser state apart in "
                              "optimizer_state.npz), which cannot be resumed safely; fit again without resuming")  # fmt: skip
    if not isinstance(document, dict) or document.get("format") != FORMAT or document.get("version") != VERSION:
        raise CheckpointError(f"{path}: not a {FORMAT} of version {VERSION}")
    payload = document.get("payload")
    if not isinstance(payload, dict) or document.get("sha256") != _sha256(payload):
        raise CheckpointError(f"{path}: checksum mismatch, the checkpoint is corrupt or was edited")
    for key, kind in _FIELDS.items():
        if not isinstance(payload.get(key), kind):
            raise CheckpointError(f"{path}: malformed checkpoint, {key!r} is missing or of the wrong type")
    if payload["iteration"] != len(payload["history"]) or any(
        not isinstance(h, dict) or h.get("iteration") != i + 1 for i, h in enumerate(payload["history"])
    ):
        raise CheckpointError(f"{path}: malformed checkpoint, its history is not iterations 1 to {payload['iteration']}")
    return payload


def resumable(out: str | os.PathLike[str] | None, resume: bool) -> bool:
    """Whether a fit asked to `resume` in folder `out` has a checkpoint there to resume from; one
    killed before its first checkpoint (or without a folder) starts afresh instead."""
    return resume and out is not None and (pathlib.Path(out) / CHECKPOINT).is_file()


def check_checkpoint(path: str | os.PathLike[str]) -> None:
    """Check that `path` is a readable, intact fit checkpoint (format, version, checksum,
    fields), before anything is compiled; whether it is of the fit to resume is checked when
    that fit loads it. **Raises:** `CheckpointError` naming the file."""
    _read(pathlib.Path(path))


def _changes(saved: dict, now: dict) -> list:
    """'key: checkpoint value, now value' for each fingerprint entry that differs."""
    def shown(v):
        text = f"{len(v)} {v}" if isinstance(v, list) else repr(v)
        return text if len(text) <= 160 else text[:157] + "..."

    return [f"{k}: {shown(saved.get(k))} in the checkpoint, {shown(now.get(k))} now" for k in sorted(set(saved) | set(now)) if saved.get(k) != now.get(k)]


def _number(path, table: dict, key: str) -> float:
    value = table.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CheckpointError(f"{path}: {key} is {value!r}, not a finite number")
    return float(value)


def _vector(path, values, p: int, what: str) -> np.ndarray:
    """`values` as a (p,) finite float vector."""
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise CheckpointError(f"{path}: {what} is not a vector of numbers") from None
    if a.shape != (p,):
        raise CheckpointError(f"{path}: {what} holds {a.size} values, this fit has {p} parameters")
    if not np.all(np.isfinite(a)):
        raise CheckpointError(f"{path}: {what} has non-finite values {a.tolist()}")
    return a


def _load(out, fingerprint: dict, loss_at) -> tuple[pathlib.Path, dict]:
    """The checkpoint file in `out` and its payload (`z` as a vector), checked against this fit.
    `loss_at(z)` gives the loss now, compared with the loss at the checkpoint's probe point."""
    path = pathlib.Path(out) / CHECKPOINT
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no checkpoint to resume from")
    saved = _read(path)
    recorded = saved["fingerprint"]
    if recorded.get("data_sha256") == NO_DATA and fingerprint.get("data_sha256") != NO_DATA:
        # written by a fit that closed over its data (e.g. a contact fit before jaxmbd passed the
        # stance as an argument): the loss at the probe point below checks the data instead
        recorded = {**recorded, "data_sha256": fingerprint["data_sha256"]}
    changes = _changes(recorded, fingerprint)
    if changes:
        raise CheckpointError(f"{path}: cannot resume, the checkpoint is of another fit ({'; '.join(changes)})")
    p = len(fingerprint["names"])
    saved["z"] = _vector(path, saved["z"], p, "z")
    then = _number(path, saved["probe"], "loss")
    now = loss_at(_vector(path, saved["probe"].get("z"), p, "the probe point"))
    if not abs(now - then) <= LOSS_RTOL * max(abs(now), abs(then)):
        raise CheckpointError(f"{path}: cannot resume, the loss at the checkpoint's point is {now!r} now and was {then!r}: "
                              "the data or the model changed")  # fmt: skip
    return path, saved


def _encode(leaves) -> list:
    """Optimiser state leaves as {dtype, shape, base64 bytes} (bit for bit)."""
    return [{"dtype": a.dtype.str, "shape": list(a.shape), "data": base64.b64encode(a.tobytes()).decode()} for a in map(np.asarray, leaves)]


def _decode(path, entries, template):
    """The optimiser state saved as `entries`, shaped like `template` (the state `init` gives)."""
    leaves, treedef = jax.tree.flatten(template)
    if not isinstance(entries, list) or len(entries) != len(leaves):
        raise CheckpointError(f"{path}: the optimiser state has {len(entries) if isinstance(entries, list) else 'no'} leaves, "
                              f"this optimiser {len(leaves)}")  # fmt: skip
    restored = []
    for i, (entry, like) in enumerate(zip(entries, leaves)):
        try:
            a = np.frombuffer(base64.b64decode(entry["data"], validate=True), np.dtype(entry["dtype"])).reshape(entry["shape"])
        except (KeyError, TypeError, ValueError, binascii.Error) as e:
            raise CheckpointError(f"{path}: optimiser state leaf {i} is unreadable ({e})") from None
        if a.dtype != like.dtype or a.shape != like.shape:
            raise CheckpointError(f"{path}: optimiser state leaf {i} is {a.dtype} {a.shape}, this optimiser needs {like.dtype} {like.shape}")
        restored.append(jnp.asarray(a))
    return jax.tree.unflatten(treedef, restored)


def _sensitivity_point(params: ParameterSet, z) -> tuple[np.ndarray, dict[str, float]]:
    """(z with every scalar within `SATURATED` of its start scale (`scales` at the start) of a
    bound of its transform moved to that distance inside it, {name moved: its bound}). Near the
    bound dv/dz underflows (exp(z) of a log parameter driven to 0), and d residuals / dz there
    says nothing of d residuals / d value."""
    z = np.asarray(z, float).copy()
    values = np.asarray(list(params.values(jnp.asarray(z)).values()), float)
    transforms = [p.transform for p, v in zip(params.parameters, params.split(jnp.asarray(z))) for _ in range(np.size(v))]
    moved = {}
    for i, (transform, value, scale) in enumerate(zip(transforms, values, params.scales(params.z0))):
        lo, hi = transform_bounds(transform)
        gap = SATURATED * scale
        bound = lo if value - lo < gap else hi if hi - value < gap else None
        if bound is not None:
            z[i] = to_unconstrained(transform, lo + gap if bound == lo else hi - gap, params.names[i])
            moved[params.names[i]] = bound
    return z, moved


def _physical_jacobian(params: ParameterSet, z, jac_z):
    """d residuals / d physical values from d residuals / d z at z (the transforms are elementwise)."""
    return np.asarray(jac_z) / params.slopes(z)[None, :]


def _result(params, z, history, status, message, residuals=None, jac_z=None, data_rows=None, jac_at=None, bounded=None,
            groups=None) -> FitResult:  # fmt: skip
    """The `FitResult` at z; `jac_z` is d residuals / dz at `jac_at` (default z; see
    `_sensitivity_point` for `bounded`, {name: bound}, the names where it is not z); `groups`
    the rows of each signal with its own residual variance (`uncertainty`)."""
    values = {k: float(v) for k, v in params.values(jnp.asarray(z)).items()}
    p = len(params)
    if jac_z is not None and residuals is not None:
        jac = _physical_jacobian(params, z if jac_at is None else jac_at, jac_z)
        unc = uncertainty(jac, residuals, list(values.values()), params.names, data_rows, params.scales(jnp.asarray(z)), groups)
        stderr, corr = dict(zip(params.names, map(float, unc.stderr))), unc.correlation
        warnings = unc.warnings + tuple(f"{n} ended at {bound:g}, a bound of its transform: the data push it further; its standard "
                                        "error and the others' are those of the fit with it free there" for n, bound in (bounded or {}).items())  # fmt: skip
    else:
        stderr, corr, warnings = {n: math.nan for n in params.names}, np.full((p, p), np.nan), ()
    return FitResult(
        names=params.names,
        units=params.units,
        initial=params.initial_values(),
        values=values,
        stderr=stderr,
        z=np.asarray(z),
        correlation=corr,
        history=history,
        status=status,
        message=message,
        identifiability=warnings,
        residuals=np.zeros(0) if residuals is None else np.asarray(residuals),
    )


# Compiled Jacobians of the most recent residual functions, so that repeated fits with new
# `args` (data) reuse them.
_JACOBIANS = collections.OrderedDict()
_JACOBIANS_KEPT = 8


def _jacobian(residuals, mode):
    key = (residuals, mode)
    if key not in _JACOBIANS:
        _JACOBIANS[key] = jaxmbd.jit(mode if callable(mode) else jax.jacfwd(residuals) if mode == "forward" else jax.jacrev(residuals))
        while len(_JACOBIANS) > _JACOBIANS_KEPT:
            _JACOBIANS.popitem(last=False)
    return _JACOBIANS[key]


class Block(NamedTuple):
    """One independent block of a least-squares problem: its residual `rows` and parameter
    `columns` (index sequences); no other parameter acts on its rows."""

    name: str
    rows: Sequence[int]
    columns: Sequence[int]


def _check_blocks(blocks: Sequence[Block], n: int, p: int, J: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """`blocks` as (name, rows, columns) index arrays, checked: the rows partition the n
    residuals, the columns the p parameters, and the Jacobian `J` (n, p) at the start is zero
    outside them. **Raises:** `ValueError` naming the block or the entry at fault."""
    parts = [(b.name, np.asarray(b.rows, int).reshape(-1), np.asarray(b.columns, int).reshape(-1)) for b in blocks]
    for what, size, k in (("rows", n, 1), ("columns", p, 2)):
        taken = np.concatenate([part[k] for part in parts])
        if sorted(taken.tolist()) != list(range(size)):
            raise ValueError(f"least_squares: the blocks' {what} must take each of the {size} {what} once "
                             f"(got {len(taken)} indices, {len(set(taken.tolist()))} distinct, range {taken.min(initial=0)}..{taken.max(initial=0)})")
    for name, rows, columns in parts:
        others = np.setdiff1d(np.arange(p), columns)
        outside = J[np.ix_(rows, others)]
        if outside.size and np.any(outside != 0.0):
            i, j = np.unravel_index(np.argmax(np.abs(outside)), outside.shape)
            raise ValueError(f"least_squares: block {name!r} is not independent: residual {rows[i]} depends on parameter {others[j]} "
                             f"of another block (d r / d z = {outside[i, j]:.3g})")
    return parts


def least_squares(
    residuals: Callable[..., jax.Array], params: ParameterSet, *, args: tuple = (), z0: ArrayLike | None = None,
    max_iter: int = 100, tol: float = 1e-10, out: str | os.PathLike[str] | None = None, resume: bool = False,
    progress: bool = True, jacobian: str | Callable[..., jax.Array] = "forward", data_rows: int | None = None,
    blocks: Sequence[Block] | None = None, groups: Sequence[ArrayLike] | None = None,
) -> FitResult:
    """Minimise 0.5 |residuals(z)|^2 by Levenberg-Marquardt (Nielsen's damping update).

    **Arguments:**
    - `residuals`: z (p,) -> (n,) jnp vector; jit-compiled here unless it already is. Priors are not added: concatenate
      `params.prior_residuals(z)` where wanted.
    - `params`: the `ParameterSet`; `z0` overrides its start vector.
    - `max_iter`; `tol`: stop when the relative decrease of the loss and the step (relative to z)
      both fall below it, or the gradient is below tol * (1 + loss).
    - `out`: folder for the checkpoint; `resume`: continue from `out`'s checkpoint (a larger
      `max_iter` continues a fit stopped by `max_iter`; other options must be the same).
    - `jacobian`: "forward" (jacfwd, best for few parameters), "reverse" (jacrev), or a function
      (z, *args) -> (n, p) that gives the Jacobian itself (for residuals in independent blocks).
    - `data_rows`: how many leading residuals are data (the rest priors), for the
      identifiability report (see `uncertainty`).
    - `blocks`: independent `Block`s of a separable problem (their rows and columns each a
      partition; checked on the Jacobian at the start). Each block has its own damping, step
      acceptance and stop test, so the fit takes every block exactly where fitting it alone
      would, while one residual and one Jacobian evaluation per iteration serve all of them.
      The history's damping is the largest of the blocks still iterating.
    - `groups`: the rows of each signal (a partition of the rows, priors with the signal whose
      problem they belong to), each with its own residual variance in the standard errors and
      identifiability (`uncertainty`), so that they do not depend on the units the rows are
      weighted in; default the blocks' rows, else one group.

    **Returns:** `FitResult` with standard errors and identifiability warnings from the
    Jacobian at the optimum.

    **Raises:** `CheckpointError` (a `ValueError`) for a checkpoint that cannot be resumed,
    `FileNotFoundError` when `resume` finds none; `ValueError` for blocks that are not a
    partition or not independent.
    """
    compiled = residuals if hasattr(residuals, "lower") else jaxmbd.jit(residuals)
    jacobian_of = _jacobian(residuals, jacobian)
    fn = lambda z: compiled(z, *args)
    jac_fn = lambda z: jacobian_of(z, *args)
    half_square = lambda z: 0.5 * float(np.sum(np.asarray(fn(jnp.asarray(z))) ** 2))
    options = {"tol": tol, "jacobian": jacobian if isinstance(jacobian, str) else "given"}
    if blocks is not None:
        options["blocks"] = [[b.name, np.asarray(b.rows, int).tolist(), np.asarray(b.columns, int).tolist()] for b in blocks]
    fingerprint = _fingerprint(params, "levenberg-marquardt", options, args)
    nblocks = 1 if blocks is None else len(blocks)
    mu: list[float | None]
    nu: list[float]
    done: list[list[str] | None]  # per block, once stopped: [status, message]
    if resume:
        path, saved = _load(out, fingerprint, half_square)
        z, history, status, message = saved["z"], saved["history"], saved["status"], saved["message"]
        mu, nu, done = _solver_state(path, saved["solver"], nblocks)
    else:
        _clear(out)
        z = np.array(params.z0 if z0 is None else z0, float)
        mu, nu, done = [None for _ in range(nblocks)], [2.0] * nblocks, [None for _ in range(nblocks)]
        history, status, message = [], None, None
    z, r = np.array(z, float), np.array(fn(jnp.asarray(z)))
    loss = 0.5 * float(r @ r)
    if not math.isfinite(loss):
        return _result(params, z, history, "diverged", f"the loss is not finite at the start point ({loss})")
    if groups is not None:
        check_groups(groups, r.shape[0])
    J = np.asarray(jac_fn(jnp.asarray(z)))
    parts = [("", np.arange(r.shape[0]), np.arange(z.shape[0]))] if blocks is None else _check_blocks(blocks, r.shape[0], z.shape[0], J)
    for b, (_, rows, columns) in enumerate(parts):
        if mu[b] is None:
            Jb = J[np.ix_(rows, columns)]
            mu[b] = 1e-3 * float(np.max(np.diag(Jb.T @ Jb), initial=1.0))
    bar = tqdm(total=max_iter, initial=len(history), desc="least squares", disable=not progress, leave=False)
    while status is None and len(history) < max_iter:
        z_new, trials = z.copy(), []
        for b, (_, rows, columns) in enumerate(parts):
            if done[b] is not None:
                continue
            rb, Jb = r[rows], J[np.ix_(rows, columns)]
            loss_b = 0.5 * float(rb @ rb)
            g = Jb.T @ rb
            if np.max(np.abs(g)) <= tol * (1.0 + loss_b):
                done[b] = ["converged", "gradient below tolerance"]
                continue
            A = Jb.T @ Jb
            step = np.linalg.solve(A + mu[b] * np.diag(np.maximum(np.diag(A), 1e-12)), -g)
            z_new[columns] += step
            trials.append((b, step, g, A, loss_b))
        if not trials:
            status, message = _overall(parts, done)
            break
        r_new = np.asarray(fn(jnp.asarray(z_new)))
        moved = False
        for b, step, g, A, loss_b in trials:
            _, rows, columns = parts[b]
            loss_new = 0.5 * float(r_new[rows] @ r_new[rows])
            predicted = -(g @ step) - 0.5 * step @ A @ step
            rho = (loss_b - loss_new) / predicted if predicted > 0 else -1.0
            if math.isfinite(loss_new) and rho > 0:
                if (loss_b - loss_new) / max(loss_b, 1e-300) < tol and np.linalg.norm(step) <= tol * (np.linalg.norm(z[columns]) + tol):
                    done[b] = ["converged", "relative decrease of the loss and step below tolerance"]
                z[columns], r[rows] = z_new[columns], r_new[rows]
                mu[b] *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu[b], moved = 2.0, True
            else:
                mu[b] *= nu[b]
                nu[b] *= 2.0
                if mu[b] > 1e16:
                    done[b] = ["converged", "no step decreases the loss (damping exhausted)"] if math.isfinite(loss_new) else [
                        "diverged", f"the loss is not finite near the best point ({loss_new}); kept the best point"]
        if moved:
            loss = 0.5 * float(r @ r)
            J = np.asarray(jac_fn(jnp.asarray(z)))
        if all(d is not None for d in done):
            status, message = _overall(parts, done)
        damping = max(mu[b] for b, *_ in trials)
        history.append({"iteration": len(history) + 1, "loss": loss, "damping": damping, "accepted": moved})
        if out is not None:  # the stop decision too, so that a resume stops where this fit does
            solver = {"mu": mu[0], "nu": nu[0]} if blocks is None else {"mu": mu, "nu": nu, "done": done}
            _save(out, {"fingerprint": fingerprint, "iteration": len(history), "z": z.tolist(), "history": history, "status": status,
                        "message": message, "probe": {"z": z.tolist(), "loss": loss}, "solver": solver})  # fmt: skip
        bar.update(1)
        bar.set_postfix(loss=f"{loss:.4g}")
    bar.close()
    if status is None:
        status, message = "max_iter", f"stopped after {max_iter} iterations"
        finished = [f"{name}: {d[1]}" for (name, *_), d in zip(parts, done) if d is not None and blocks is not None]
        message += f" ({'; '.join(finished)})" if finished else ""
    jac_at, bounded = _sensitivity_point(params, z)
    if bounded:
        J = np.asarray(jac_fn(jnp.asarray(jac_at)))
    if groups is None and blocks is not None:
        groups = [np.asarray(b.rows, int) for b in blocks]
    return _result(params, z, history, status, message, r, J, data_rows, jac_at, bounded, groups)


def _overall(parts, done: list) -> tuple[str, str]:
    """The fit's status and message once every block has stopped: "diverged" if one did."""
    status = "diverged" if any(d[0] == "diverged" for d in done) else "converged"
    if len(parts) == 1:
        return status, done[0][1]
    return status, "; ".join(f"{name}: {d[1]}" for (name, *_), d in zip(parts, done))


def _solver_state(path, solver: dict, nblocks: int) -> tuple[list[float | None], list[float], list[list[str] | None]]:
    """The damping mu, its factor nu and each block's stop ([status, message] or None) of a
    Levenberg-Marquardt checkpoint with `nblocks` blocks (one: plain numbers, no stops)."""
    if nblocks == 1 and "done" not in solver:
        return [_number(path, solver, "mu")], [_number(path, solver, "nu")], [None]
    mus, nus, stops = (solver.get(k) for k in ("mu", "nu", "done"))
    if not (isinstance(mus, list) and isinstance(nus, list) and isinstance(stops, list) and len(mus) == len(nus) == len(stops) == nblocks):
        raise CheckpointError(f"{path}: the solver state is not that of {nblocks} blocks")
    if not all(d is None or (isinstance(d, list) and len(d) == 2 and all(isinstance(x, str) for x in d)) for d in stops):
        raise CheckpointError(f"{path}: malformed block stops {stops!r}")
    return [_number(path, {"mu": v}, "mu") for v in mus], [_number(path, {"nu": v}, "nu") for v in nus], list(stops)


def minimize(
    loss: Callable[[jax.Array], jax.Array], params: ParameterSet, *, optimizer: str = "adam", steps: int = 500,
    learning_rate: float = 1e-2, tol: float = 1e-12, residuals: Callable[[jax.Array], jax.Array] | None = None,
    z0: ArrayLike | None = None, out: str | os.PathLike[str] | None = None, resume: bool = False, progress: bool = True,
    groups: Sequence[ArrayLike] | None = None,
) -> FitResult:
    """Minimise a scalar loss(z) with optax: "adam" (cosine-decayed learning rate) or "lbfgs"
    (with optax's zoom line search).

    Stops after `steps`, when the loss changes by less than `tol` (relative) over 10 iterations,
    or with status "diverged" on a non-finite or exploding loss, keeping the best point.
    `residuals` (optional, z -> (n,)) gives standard errors and identifiability at the end
    (`groups` as in `least_squares`).
    Checkpoint and `resume` as in `least_squares`, the optimiser state included; Adam's
    learning-rate schedule depends on `steps`, so a resumed Adam fit needs the same `steps`.
    """
    if optimizer == "adam":
        opt = optax.adam(optax.cosine_decay_schedule(learning_rate, steps, alpha=0.01))
        options = {"optimizer": optimizer, "learning_rate": learning_rate, "steps": steps, "tol": tol}
    elif optimizer == "lbfgs":
        opt = optax.lbfgs()
        options = {"optimizer": optimizer, "tol": tol}
    else:
        raise ValueError(f"unknown optimizer {optimizer!r}; use 'adam' or 'lbfgs'")
    value_and_grad = optax.value_and_grad_from_state(loss) if optimizer == "lbfgs" else jax.value_and_grad(loss)

    @jaxmbd.jit
    def step(z, state):
        if optimizer == "lbfgs":
            value, grad = value_and_grad(z, state=state)
            updates, state = opt.update(grad, state, z, value=value, grad=grad, value_fn=loss)
        else:
            value, grad = value_and_grad(z)
            updates, state = opt.update(grad, state, z)
        return optax.apply_updates(z, updates), state, value

    z = jnp.asarray(params.z0 if z0 is None else z0, float)
    state = opt.init(z)
    history, best_z, best, status, message = [], np.asarray(z), math.inf, None, None
    fingerprint = _fingerprint(params, f"optax-{optimizer}", options)
    if resume:
        path, saved = _load(out, fingerprint, lambda z: float(loss(jnp.asarray(z))))
        z, history, status, message = jnp.asarray(saved["z"]), saved["history"], saved["status"], saved["message"]
        best, best_z = _number(path, saved["solver"], "best"), _vector(path, saved["solver"].get("best_z"), len(params), "best_z")
        state = _decode(path, saved["solver"].get("state"), state)
    else:
        _clear(out)
    bar = tqdm(total=steps, initial=len(history), desc=optimizer, disable=not progress, leave=False)
    while status is None and len(history) < steps:
        z_new, state_new, value = step(z, state)
        value = float(value)
        if not math.isfinite(value) or (math.isfinite(best) and value > EXPLODING * max(best, 1e-300)):
            status, message = "diverged", f"the loss became {value} at iteration {len(history) + 1}; kept the best point"
            break
        if value < best:
            best, best_z = value, np.asarray(z)
        history.append({"iteration": len(history) + 1, "loss": value})
        z_value, z, state = z, z_new, state_new  # z_value: where the loss is `value`
        if len(history) > 10 and abs(history[-11]["loss"] - value) <= tol * max(abs(value), 1e-300):
            status, message = "converged", "loss change over 10 iterations below tolerance"
        if out is not None:
            _save(out, {"fingerprint": fingerprint, "iteration": len(history), "z": np.asarray(z).tolist(), "history": history,
                        "status": status, "message": message, "probe": {"z": np.asarray(z_value).tolist(), "loss": value},
                        "solver": {"best": best, "best_z": best_z.tolist(), "state": _encode(jax.tree.leaves(state))}})  # fmt: skip
        bar.update(1)
        bar.set_postfix(loss=f"{value:.4g}")
    bar.close()
    if status is None:
        status, message = "max_iter", f"stopped after {steps} iterations"
    final = float(loss(jnp.asarray(z)))
    if status != "diverged" and math.isfinite(final) and final < best:
        best, best_z = final, np.asarray(z)
    r = jac = None
    jac_at, bounded = _sensitivity_point(params, best_z)
    if residuals is not None:
        r = np.asarray(jaxmbd.jit(residuals)(jnp.asarray(best_z)))
        jac = np.asarray(jaxmbd.jit(jax.jacfwd(residuals))(jnp.asarray(jac_at)))
    return _result(params, best_z, history, status, message, r, jac, None, jac_at, bounded, groups)
