"""Plots of a finished sweep (PNG files): metric maps, Pareto front, parallel coordinates,
the best designs' motions; `pareto_front` is the non-dominated set of a table.

`[plots]` keys of a sweep config (every one optional; a missing one skips its figure):
`map` (two design-variable columns) with `map_metrics` (metric columns, one map_<metric>.png
each); `pareto` (two metric columns) with `pareto_senses` ("min" | "max" each, default "min"),
pareto.png; `parallel` (columns, default the design variables and the Pareto metrics),
parallel.png; `best_metric`, `best_sense`, `best_k` (default 3) and `best_coordinate`
("body.x|y|phi"): the k best successful designs re-run and that coordinate plotted over time,
best_motions.png. Failed designs (status != 0) are marked with a red x and left out of the rest.

The figures are `matplotlib.figure.Figure` objects (`jaxmbd.files.figure`), never pyplot
figures, so drawing them neither selects nor changes the caller's matplotlib backend; each PNG is
written atomically (`save_figure`): a killed run leaves the previous file, never half of one.
"""

import json
import pathlib

import jax
import numpy as np

import jaxmbd
from jaxmbd import RESULTS, ModelError
from jaxmbd.files import figure, save_figure

from .analysis import analysis_model, solve_design
from .metrics import coordinate_index
from .table import CSV_NAME, UNITS_NAME, read_table


def pareto_front(values, senses):
    """Non-dominated rows of values (n, k): mask (n,). senses: "min" or "max" per column. A row
    is dominated when another is at least as good in every column and better in one; rows with
    nan are never on the front. O(n log n) sweep for k = 2, else pairwise."""
    v = np.asarray(values, float)
    sign = np.array([1.0 if s == "min" else -1.0 if s == "max" else np.nan for s in senses])
    if np.isnan(sign).any() or len(sign) != v.shape[1]:
        raise ModelError(f"pareto senses must be 'min' or 'max', one per column, got {senses}")
    v = v * sign  # all minimised
    ok = np.all(np.isfinite(v), axis=1)
    front = np.zeros(len(v), bool)
    idx = np.flatnonzero(ok)
    if v.shape[1] == 2:  # sorted by column 0 (ties by column 1): the front is a running minimum of column 1
        best1, best0 = np.inf, np.inf  # lowest column 1 so far, and the column 0 where first reached
        for i in idx[np.lexsort((v[idx, 1], v[idx, 0]))]:
            a, b = v[i]
            if b < best1:
                front[i], best1, best0 = True, b, a
            elif b == best1:
                front[i] = not best0 < a  # equal to the row that set best1: not dominated
        return front
    for i in idx:
        better = np.all(v[idx] <= v[i], axis=1) & np.any(v[idx] < v[i], axis=1)
        front[i] = not better.any()
    return front


def _label(name, units):
    unit = units.get(name, "")
    return f"{name} ({unit})" if unit else name


def _failed(table):
    """Designs whose run failed (a warning status, such as energy drift, is not a failure)."""
    return RESULTS.is_failure(np.asarray(table["status"]))


def plot_map(table, units, x, y, metric, file):
    """Metric over two design variables: pcolormesh on a full grid, else tricontourf; failed x."""
    fx, fy, fz, bad = table[x], table[y], np.where(_failed(table), np.nan, table[metric]), _failed(table)
    fig, ax = figure((6, 4.5))
    ux, uy = np.unique(fx), np.unique(fy)
    if len(ux) * len(uy) == len(fx) and len(np.unique(np.stack([fx, fy], 1), axis=0)) == len(fx):
        grid = np.full((len(uy), len(ux)), np.nan)
        grid[np.searchsorted(uy, fy), np.searchsorted(ux, fx)] = fz
        mesh = ax.pcolormesh(ux, uy, np.ma.masked_invalid(grid), shading="nearest")
    else:
        good = np.isfinite(fz)
        mesh = ax.tricontourf(fx[good], fy[good], fz[good], levels=14)
        ax.plot(fx[good], fy[good], "k.", ms=2)
    fig.colorbar(mesh, ax=ax, label=_label(metric, units))
    if bad.any():
        ax.plot(fx[bad], fy[bad], "rx", ms=7, label="failed design")
        ax.legend(loc="best", fontsize=8)
    ax.set_xlabel(_label(x, units))
    ax.set_ylabel(_label(y, units))
    fig.tight_layout()
    save_figure(fig, file, dpi=110)


def plot_pareto(table, units, metrics, senses, file):
    """Two metrics of the successful designs, the non-dominated set highlighted."""
    ok = ~_failed(table)
    v = np.stack([table[m] for m in metrics], 1)
    front = pareto_front(np.where(ok[:, None], v, np.nan), senses) & ok
    fig, ax = figure((6, 4.5))
    ax.plot(v[ok, 0], v[ok, 1], ".", color="0.6", label="designs")
    order = np.argsort(v[front, 0])
    ax.plot(v[front, 0][order], v[front, 1][order], "o-", color="C3", label="Pareto front")
    ax.set_xlabel(f"{_label(metrics[0], units)} [{senses[0]}]")
    ax.set_ylabel(f"{_label(metrics[1], units)} [{senses[1]}]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, file, dpi=110)
    return front


def plot_parallel(table, units, columns, file, highlight=None):
    """Parallel coordinates of the successful designs, each column scaled to [0, 1]."""
    ok = ~_failed(table)
    v = np.stack([table[c] for c in columns], 1)[ok]
    lo, hi = np.nanmin(v, 0), np.nanmax(v, 0)
    u = (v - lo) / np.where(hi > lo, hi - lo, 1.0)
    fig, ax = figure((1.6 * len(columns) + 2, 4.5))
    ax.plot(np.arange(len(columns)), u.T, color="0.5", alpha=0.3, lw=0.7)
    if highlight is not None and highlight[ok].any():
        ax.plot(np.arange(len(columns)), u[highlight[ok]].T, color="C3", lw=1.4)
    ax.set_xticks(np.arange(len(columns)), [f"{_label(c, units)}\n[{a:.3g}, {b:.3g}]" for c, a, b in zip(columns, lo, hi)], fontsize=7)
    ax.set_ylabel("scaled to each column's range")
    fig.tight_layout()
    save_figure(fig, file, dpi=110)


def best_designs(table, metric, sense="min", k=3):
    """Row numbers of the k best successful designs by `metric`."""
    ok = np.flatnonzero(~_failed(table) & np.isfinite(table[metric]))
    order = np.argsort(table[metric][ok] if sense == "min" else -table[metric][ok])
    return ok[order[:k]]


def plot_best_motions(loaded, table, rows, coordinate, file):
    """Re-run the designs `rows` and plot `coordinate` over time."""
    model, design, _, analysis, _, _ = loaded
    model = analysis_model(model, analysis)
    pset = design.parameter_set(model)
    z = np.stack([table[n][rows] for n in design.names], 1)
    body, axis = coordinate_index(model, coordinate)
    sols = jaxmbd.jit(jax.vmap(lambda zi: solve_design(model, pset, analysis, zi)[1]))(z)
    fig, ax = figure((6, 4))
    for r, (t, q) in enumerate(zip(np.asarray(sols.t), np.asarray(sols.q))):
        ax.plot(t, q[:, body, axis], label=", ".join(f"{n}={table[n][rows[r]]:.4g}" for n in design.names))
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"{coordinate} ({'rad' if coordinate.endswith('.phi') else 'm'})")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, file, dpi=110)


def plot_sweep(out_dir, config: dict, loaded=None) -> list:
    """Draw the figures that `config["plots"]` asks for from `out_dir`/sweep.csv; `config` the
    config file's dict (`model_files.read_config`), `loaded` its `config.load_config` tuple, needed
    only for the best designs' motions (which are re-run; skipped without it). Returns the
    files written."""
    out = pathlib.Path(out_dir)
    plots = config.get("plots", {})
    table = read_table(out / CSV_NAME)
    units = json.loads((out / UNITS_NAME).read_text()) if (out / UNITS_NAME).is_file() else {}
    names = [d.get("name") or d["path"] for d in config.get("design", ())]
    written = []
    if "map" in plots:
        x, y = plots["map"]
        for metric in plots.get("map_metrics", ()):
            file = out / f"map_{metric}.png"
            plot_map(table, units, x, y, metric, file)
            written.append(file)
    front = None
    if "pareto" in plots:
        senses = plots.get("pareto_senses", ["min", "min"])
        front = plot_pareto(table, units, plots["pareto"], senses, out / "pareto.png")
        written.append(out / "pareto.png")
    columns = plots.get("parallel", names + list(plots.get("pareto", ())))
    if len(columns) >= 2:
        plot_parallel(table, units, columns, out / "parallel.png", highlight=front)
        written.append(out / "parallel.png")
    if "best_metric" in plots and "best_coordinate" in plots and loaded is not None:
        rows = best_designs(table, plots["best_metric"], plots.get("best_sense", "min"), int(plots.get("best_k", 3)))
        if len(rows):
            plot_best_motions(loaded, table, rows, plots["best_coordinate"], out / "best_motions.png")
            written.append(out / "best_motions.png")
    return written
