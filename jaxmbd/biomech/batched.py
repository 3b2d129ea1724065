"""One compiled inverse dynamics for many trials of one model structure.

The engine's `inverse_dynamics` compiles once per model structure (the pytree of the driven
model: its bodies, drivers and loads, not their values) and per array shape. Trials differ in
length, so each is padded to a bucket length (`bucket`: at most half again its samples) by holding
its last sample beyond its end, and a batch is padded to a bucket count by repeating its first
trial; the padded rows are dropped afterwards. Trials of one structure then share one vmapped
program, whatever their data and (within a bucket) their lengths.

Padding leaves the results at the real samples exact: the driver reactions there depend on the
motion (q, qd, qdd), the constraint Jacobian and the applied loads at those instants; the loads'
piecewise-linear functions are unchanged up to their last real knot, and the driver functions
(whose not-a-knot splines shift with extra knots) enter only Phi and gamma, not the multipliers.
"""

from __future__ import annotations

import functools
import hashlib
import pathlib
import time

import equinox as eqx
import jax
import numpy as np

from jaxmbd import PiecewiseLinear, Spline, inverse_dynamics, jit
from jaxmbd.files import write_atomic

#: Shortest padded trial (samples) and the smallest batch bucket.
SMALLEST_LENGTH = 16


def bucket(n: int, smallest: int = 1) -> int:
    """The smallest size 1, 2, 3, 4, 6, 8, 12, ... (2^k or 3 * 2^(k-1)) at least n and `smallest`."""
    need, k = max(n, smallest), 0
    while True:
        for size in (2**k, 3 * 2 ** (k - 1)) if k else (1,):
            if size >= need:
                return size
        k += 1


def pad_samples(x, length: int):
    """x (..., n) extended to (..., length) by holding its last value."""
    x = np.asarray(x, dtype=float)
    return np.concatenate([x, np.repeat(x[..., -1:], length - x.shape[-1], axis=-1)], axis=-1)


def pad_knots(t, length: int):
    """Knots t (..., n) extended to (..., length) at the last step beyond the end."""
    t = np.asarray(t, dtype=float)
    step = t[..., -1:] - t[..., -2:-1]
    return np.concatenate([t, t[..., -1:] + step * np.arange(1, length - t.shape[-1] + 1)], axis=-1)


def pad_functions(model, length: int):
    """`model` with every `Spline` and `PiecewiseLinear` of time extended to `length` knots."""

    def pad(fn):
        if not _is_sampled(fn) or np.shape(fn.t)[-1] == length:
            return fn
        return type(fn)(pad_knots(fn.t, length), pad_samples(fn.values, length))

    return jax.tree_util.tree_map(pad, model, is_leaf=_is_sampled)


def unpad_functions(model, length: int):
    """`model` with every `Spline` and `PiecewiseLinear` cut back to its first `length` knots
    (host arrays: no program is compiled for the new shapes)."""

    def cut(fn):
        if not _is_sampled(fn):
            return fn
        return with_samples(fn, np.asarray(fn.t)[..., :length], np.asarray(fn.values)[..., :length])

    return jax.tree_util.tree_map(cut, model, is_leaf=_is_sampled)


def with_samples(fn, t, values):
    """`fn` (a `PiecewiseLinear`, or a `Spline` without knot second derivatives) through the
    samples `t`, `values` as they are (host arrays stay on the host), rebuilt from its tree
    structure: no `__init__`, a tenth of `eqx.tree_at`'s cost."""
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(fn), (t, values))


def _is_sampled(x) -> bool:
    return isinstance(x, (Spline, PiecewiseLinear))


def _driver_reactions(models, t, q, qd, qdd):
    """(batch, n, ndriver) driver reactions of stacked models along stacked motions."""
    return jax.vmap(lambda m, *motion: inverse_dynamics(m, *motion)["driver_reactions"])(models, t, q, qd, qdd)


#: How many compiled programs `_PROGRAMS` keeps; beyond it the least recently used one is dropped.
PROGRAMS_KEPT = 32
#: Compiled `_driver_reactions` by argument structure, shapes and dtypes (never by values), most
#: recently used last.
_PROGRAMS: dict[tuple, jax.stages.Compiled] = {}
#: Folder of traced programs kept across processes (`use_program_cache`); None: none.
_FOLDER: list = [None]


def use_program_cache(folder) -> None:
    """Keep the traced programs in `folder` too (`jax.export` serializations named by the
    structure, shapes and dtypes of their arguments, the JAX and equinox versions, the backend
    and a hash of jaxmbd's source), so that a new process skips tracing a model structure met before; `None`
    stops it. XLA's own compilation cache (`jax_compilation_cache_dir`) then skips compiling.
    The command line sets it; nothing in the library does."""
    _FOLDER[0] = None if folder is None else pathlib.Path(folder)


@functools.cache
def _source_hash() -> str:
    """sha256 of jaxmbd's Python source (the engine and this layer), so edited code is never served stale programs."""
    root = pathlib.Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


class _NotPlain(Exception):
    """A static value that is not plain data: its text would hold an object address."""


def _plain(value) -> str:
    """`value` as text: numbers, strings, None, tuples, lists and dicts of them, and stateless
    sentinels (equinox's field placeholder) by their type; `_NotPlain` for anything else."""
    if value is None or isinstance(value, (bool, int, float, str, np.generic)):
        return repr(value)
    if isinstance(value, (tuple, list)):
        return f"{type(value).__name__}({', '.join(map(_plain, value))})"
    if isinstance(value, dict):
        return f"dict({', '.join(sorted(map(_plain, value.items())))})"
    if getattr(value, "__dict__", None) == {} and not callable(value):
        return f"{type(value).__module__}.{type(value).__qualname__}()"
    raise _NotPlain(type(value).__qualname__)


def _structure(tree) -> str:
    """The argument structure `tree` (a PyTreeDef) as text of its node types and static values
    only: equal for equal structures in every process, whatever the objects' addresses."""
    node = tree.node_data()
    if node is None:
        return "*"
    kind, aux = node
    return f"{kind.__module__}.{kind.__qualname__}[{_plain(aux)}]({', '.join(map(_structure, tree.children()))})"


def _serialized_path(tree, avals):
    """Where the program of this argument structure is kept, or None (no folder, or a structure
    holding a static value that is not plain data)."""
    if _FOLDER[0] is None:
        return None
    try:
        structure = _structure(tree)
    except _NotPlain:
        return None
    description = f"{structure}|{avals}|{jax.__version__}|{eqx.__version__}|{jax.default_backend()}|{_source_hash()}"
    return _FOLDER[0] / f"driver_reactions-{hashlib.sha256(description.encode()).hexdigest()[:32]}.jaxexport"


def _traced(tree, leaves, path):
    """The flat-argument program of `_driver_reactions`: deserialized from `path` when it is
    there, else traced (and written to `path`, when given)."""
    def flat(*xs):
        return _driver_reactions(*jax.tree_util.tree_unflatten(tree, xs))

    if path is None:
        return jit(flat)
    try:
        data = path.read_bytes()
    except OSError:  # not kept yet
        data = None
    if data is not None:
        try:
            return jit(jax.export.deserialize(bytearray(data)).call)
        except ImportError:  # serialization needs the flatbuffers package
            return jit(flat)
        except Exception:  # a damaged or foreign file: trace the program again and replace it
            pass
    exported = jax.export.export(jax.jit(flat))(*(jax.ShapeDtypeStruct(np.shape(x), np.result_type(x)) for x in leaves))
    try:
        data = exported.serialize()
    except ImportError:
        return jit(flat)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, data)  # a concurrent run reads the old file or the whole new one
    return jit(exported.call)


def _compiled(args) -> tuple[jax.stages.Compiled, list, float]:
    """(the compiled program of `args`' leaves, the leaves, seconds spent tracing and compiling
    it now: 0 when it was compiled before in this process)."""
    leaves, tree = jax.tree_util.tree_flatten(args)
    avals = tuple((np.shape(x), np.result_type(x).str) for x in leaves)
    key = (tree, avals)
    if key in _PROGRAMS:
        _PROGRAMS[key] = _PROGRAMS.pop(key)  # now the most recently used
        return _PROGRAMS[key], leaves, 0.0
    start = time.perf_counter()
    program = _traced(tree, leaves, _serialized_path(tree, avals)).trace(*leaves).lower().compile()
    _PROGRAMS[key] = program
    while len(_PROGRAMS) > PROGRAMS_KEPT:
        del _PROGRAMS[next(iter(_PROGRAMS))]
    return program, leaves, time.perf_counter() - start


def pad_rows(x, length: int):
    """x (n, ...) extended to (length, ...) by repeating its last row."""
    x = np.asarray(x, dtype=float)
    return np.concatenate([x, np.repeat(x[-1:], length - x.shape[0], axis=0)], axis=0)


def driver_reactions(models, times, motions) -> tuple[list[np.ndarray], list[dict]]:
    """Driver reactions (n_i, ndriver) N or N m of each engine model `models[i]` along its motion
    `motions[i]` = (q, qd, qdd), each (n_i, nbody, 3), at `times[i]` (n_i,) s: one vmapped call
    per group of trials that share a model structure and a bucket length.

    **Returns:** (the reactions, per trial a dict of its group's `compile_s` (0 when the program
    was compiled before in this process), `solve_s`, `padded_samples` and `batch`).
    **Raises:** `ValueError` when the lists differ in length or a trial has fewer than 2 samples.
    """
    if not len(models) == len(times) == len(motions):
        raise ValueError(f"driver_reactions: {len(models)} models, {len(times)} time vectors and {len(motions)} motions")
    groups: dict = {}
    for i, (model, t) in enumerate(zip(models, times)):
        if len(t) < 2:
            raise ValueError(f"driver_reactions: trial {i} has {len(t)} sample(s); at least 2 are needed")
        length = bucket(len(t), SMALLEST_LENGTH)
        leaves, tree = jax.tree_util.tree_flatten(pad_functions(model, length))
        key = (tree, length, tuple(np.shape(x) for x in leaves))
        groups.setdefault(key, []).append((i, leaves))
    out: list = [None] * len(models)
    info: list = [None] * len(models)
    for (tree, length, _), members in groups.items():
        rows = [members[k % len(members)] for k in range(bucket(len(members)))]  # the batch padded with its first trial
        batch = jax.tree_util.tree_unflatten(tree, [np.stack([np.asarray(x) for x in xs]) for xs in zip(*(leaves for _, leaves in rows))])
        t = np.stack([pad_knots(times[i], length) for i, _ in rows])
        q, qd, qdd = (np.stack([pad_rows(motions[i][k], length) for i, _ in rows]) for k in range(3))
        program, leaves, compile_s = _compiled((batch, t, q, qd, qdd))
        start = time.perf_counter()
        result = np.asarray(program(*leaves))
        stats = dict(compile_s=compile_s, solve_s=time.perf_counter() - start, padded_samples=length, batch=len(rows))
        for k, (i, _) in enumerate(members):
            out[i], info[i] = result[k, : len(times[i])], stats
    return out, info
