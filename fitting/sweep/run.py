"""Running a sweep: one jitted, vmapped analysis over chunks of designs, sharded over the devices.

`sweep` jits the analysis once (`evaluator`, kept for the next call with the same model and
options), `vmap`s it over chunks of designs, splits each chunk over all local devices along a
1-D mesh, and appends each chunk's rows to the table at once (`table`), so an interrupted sweep
loses only the chunk in flight and `resume=True` continues after the rows already written. With
several `jax.distributed` processes, process p runs the designs with index % nprocess == p and
writes sweep-<p>.csv (`merge_tables` joins them).
"""

import collections
import json
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

import jaxmbd
from jaxmbd import ModelError, check_constraint_rank, check_fully_driven
from jaxmbd.files import append_rows, csv_line, write_atomic

from . import store
from .analysis import Analysis, analysis_model, check_grid, solve_design
from .design import Design, check_physical
from .lock import locked
from .metrics import STATUS, Metrics, design_metrics, metric_units
from .table import CSV_NAME, UNITS_NAME, complete_rows, read_table, start_table, write_parquet


def evaluator(model, design: Design, analysis: Analysis, metrics: Metrics):
    """A jitted f(values (batch, nvar)) -> (metrics (batch, nmetric), status (batch,), t_fail (batch,))."""
    model = analysis_model(model, analysis)
    pset = design.parameter_set(model)
    if analysis.type != "simulate":
        check_grid(analysis)  # fail early on a bad time grid

    def one(z):
        return design_metrics(*solve_design(model, pset, analysis, z), analysis, metrics)

    return jaxmbd.jit(jax.vmap(one))


EVALUATORS_KEPT = 8  # compiled evaluators kept, so that a resumed or repeated sweep in one process compiles once
_EVALUATORS: collections.OrderedDict = collections.OrderedDict()  # least recently used first


def _cached_evaluator(model, design, analysis, metrics):
    leaves, treedef = jax.tree_util.tree_flatten(model)
    paths = tuple(v.path for v in design.variables)  # names, ranges and levels do not change the function
    key = (paths, analysis, metrics, treedef, tuple((np.shape(x), np.asarray(x).tobytes()) for x in leaves))
    if key in _EVALUATORS:
        _EVALUATORS.move_to_end(key)
    else:
        _EVALUATORS[key] = evaluator(model, design, analysis, metrics)
        while len(_EVALUATORS) > EVALUATORS_KEPT:
            _EVALUATORS.popitem(last=False)
    return _EVALUATORS[key]


def sweep(model, design: Design, values, analysis: Analysis, metrics: Metrics = Metrics(), *, out,
          chunk=64, resume=False, progress=True, devices=None) -> dict:
    """Run `analysis` on every design point and write `out`/sweep.csv and `out`/units.json.

    **Arguments:** `values` (ndesign, nvar) from a `Design` sampler; `chunk` designs per vmapped
    call (rounded up to a multiple of the device count); `devices` default `jax.local_devices()`,
    a chunk is split over them along a 1-D mesh; `resume` keeps the complete rows already in the
    CSV (appending after them; a cut last line is dropped) and runs only the missing designs.
    Without `resume` a table already in `out` from the same configuration is replaced by a fresh
    run. The configuration is recorded in `out`/sweep_meta.json (see `store`). Under
    `jax.distributed` with P > 1 processes, process p takes the designs with index % P == p and
    writes `out`/sweep-<p>.csv. Also writes sweep.parquet when pyarrow is importable.

    **Returns** `read_table` of this process's finished CSV.

    **Raises** `ModelError` before anything runs when a design value is outside its physical
    range (`check_physical`), when `out` holds a sweep of another configuration (with or without
    `resume`; the message names the keys that changed) or a table of unknown origin, or when
    another live process is writing `out`; `OSError` from the disk, leaving the rows already
    written intact.
    """
    values = np.asarray(values, float).reshape(-1, len(design.variables))
    out = pathlib.Path(out)
    model = analysis_model(model, analysis)
    check_physical(model, design, values)
    if analysis.type != "simulate":
        check_fully_driven(model, "a kinematics sweep")
    check_constraint_rank(model, model.q0, analysis.t0, "sweep")
    units = metric_units(model, metrics)
    columns = ["index", *design.names, *units, "status", "status_message", "t_fail_s"]
    config = store.sweep_config(model, design, values, analysis, metrics)
    nproc, proc = jax.process_count(), jax.process_index()
    path = out / (CSV_NAME if nproc == 1 else f"sweep-{proc}.csv")
    mine = range(proc, len(values), nproc)
    out.mkdir(parents=True, exist_ok=True)
    with locked(out, ".lock" if nproc == 1 else f".lock-{proc}"):
        store.check_folder(out, config, columns, resume)
        write_atomic(out / UNITS_NAME, json.dumps(
            {**{v.label: v.unit for v in design.variables}, **units, "t_fail_s": "s"}, indent=2) + "\n")
        done = start_table(path, columns, resume, mine)
        todo = np.array([i for i in mine if i not in done], int)
        bar = _progress(len(mine), len(mine) - len(todo), progress)
        _run(path, _cached_evaluator(model, design, analysis, metrics), values, todo, chunk, devices, bar)
        bar.close()
        table = read_table(path)
        write_parquet(table, path.with_suffix(".parquet"))
    return table


def _run(path, evaluate, values, todo, chunk, devices, bar):
    """Evaluate the designs `todo` chunk by chunk, appending each chunk's rows to the table at `path`."""
    devices = list(jax.local_devices() if devices is None else devices)
    sharding = NamedSharding(Mesh(np.array(devices), ("designs",)), PartitionSpec("designs"))
    size = max(1, math.ceil(int(chunk) / len(devices))) * len(devices)
    with open(path, "a", newline="") as handle:
        for start in range(0, len(todo), size):
            idx = todo[start : start + size]
            batch = values[np.concatenate([idx, np.full(size - len(idx), idx[-1])])]  # pad: repeat the last
            m, status, t_fail = jax.device_get(evaluate(jax.device_put(jnp.asarray(batch), sharding)))
            append_rows(handle, [
                [int(i), *map(repr, values[i].tolist()), *map(repr, np.asarray(m[r], float).tolist()),
                 int(status[r]), STATUS.get(int(status[r]), "unknown status"), repr(float(t_fail[r]))]
                for r, i in enumerate(idx)
            ])
            bar.update(len(idx))


def merge_tables(out) -> dict:
    """Join the per-process sweep-<p>.csv of a multi-process sweep into `out`/sweep.csv (by index,
    the complete rows of each; written through a temporary file); returns its `read_table`.
    **Raises** `ModelError` without `out`/sweep_meta.json or where a part is not of that sweep."""
    out = pathlib.Path(out)
    parts = sorted(out.glob("sweep-*.csv"))
    meta = store.read_meta(out)
    if not parts or meta is None:
        raise ModelError(f"{out}: no sweep-<process>.csv with a {store.META_NAME} to merge")
    columns, every = meta["columns"], range(int(meta["config"]["values"]["n"]))
    with locked(out):
        rows = {}
        for part in parts:
            for i, line in complete_rows(part, columns, every).items():
                rows.setdefault(i, line)
        write_atomic(out / CSV_NAME, csv_line(columns) + "".join(rows[i] for i in sorted(rows)))
        return read_table(out / CSV_NAME)


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress(total, initial, enabled):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="design", desc="sweep", smoothing=0.1)

