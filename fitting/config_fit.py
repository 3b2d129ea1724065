"""The fit that a config file describes (`fit_config.load_fit_config`): residuals over the
training windows, the optimiser, and the report, curves and figure over all windows.

Each window [t0, t1] is simulated (or, for "kinematics", solved) on t0, t0 + dt, ... up to the
first grid time at or after t1, and the result is interpolated linearly at the measured samples
inside the window. A window's start (`[analysis] initial`):

- "measured": the targets' values and rates at t0, each from a quadratic least-squares fit to
  its samples in [t0, t0 + initial_span];
- "fitted" (default): those as the start point, then fitted: with the parameters for a
  training window, alone (the parameters held) on the first `initial_span` s of a held-out one,
  whose RMSE then leaves those samples out. Rates differentiated from noisy samples are poor
  (0.5 deg of noise at 100 Hz gives about 1 rad/s over 0.05 s), and a biased start biases the
  parameters;
- "model": the model's q0, qd0.

A start of target values and rates is put in place by adding the targets as drivers with those
values and rates and assembling the state onto the constraints (`jaxmbd.assemble`); what the
targets leave free keeps the model's q0, qd0 as nearly as the constraints allow. Residuals are
sqrt(weight) (fitted - measured) in each target's config unit (deg, mm, ...), so the unit sets
the scale of a term; priors follow. The standard errors give each target its own residual
variance (`ConfigFit.groups`), so that they do not depend on those units.
"""

import dataclasses
import math
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

import jaxmbd
from jaxmbd import RESULTS, AbstractFixedStep, Checks, Linear, State, solver_named
from jaxmbd.files import figure, save_figure

from .fit_config import FitConfig, Quantity, Signal, driven
from .losses import marker_positions
from .optimize import least_squares, minimize
from .params import Parameter, ParameterSet
from .result import FitResult


#: Standard deviations (SI: rad or m, rad/s or m/s) of the very weak priors about the measured start
#: values and rates: their precision is below 1e-5 of the data's (0.5 deg of noise at 100 Hz over
#: 1 s), so they move a fitted start by a negligible amount, and they set the scale of the start
#: parameters in the identifiability report, which would otherwise judge a rate near 0 by its
#: own tiny value.
START_PRIOR_SD, START_RATE_PRIOR_SD = 1.0, 10.0


def grid_end(window, dt) -> float:
    """The first time t0 + n dt (n >= 1) at or after the window's end."""
    t0, t1 = window
    return t0 + dt * max(1, math.ceil((t1 - t0) / dt - 1e-9))


def samples(target: Signal, window) -> tuple[np.ndarray, np.ndarray]:
    """(time, measured SI) of `target` inside `window` and the target's own window."""
    lo, hi = max(window[0], target.window[0]), min(window[1], target.window[1])
    keep = (target.time >= lo - 1e-12) & (target.time <= hi + 1e-12)
    return target.time[keep], target.value[keep]


def measured_start(target: Signal, t0: float, span: float) -> tuple[float, float]:
    """(value SI, rate SI/s) of `target` at t0: a quadratic least-squares fit to its samples in
    [t0, t0 + span] (at least three); **Raises** `ValueError` if there are fewer."""
    keep = (target.time >= t0 - 1e-12) & (target.time <= t0 + span + 1e-12)
    if keep.sum() < 3:
        raise ValueError(f"target {target.name!r}: {int(keep.sum())} samples in [{t0:g}, {t0 + span:g}] s, the measured "
                         "initial state needs 3 (raise [analysis] initial_span)")  # fmt: skip
    c = np.polyfit(target.time[keep] - t0, target.value[keep], 2)
    return float(c[2]), float(c[1])


def quantity_of(q, quantity: Quantity):
    """The measured quantity (ns,) SI along body coordinates q (ns, nbody, 3)."""
    if quantity.kind == "angle":
        return q[:, quantity.body, 2] - q[:, quantity.other, 2]
    if quantity.kind == "point":
        return marker_positions(q, [quantity.body], np.asarray([quantity.at], dtype=float))[:, 0, quantity.axis]
    return q[:, quantity.body, quantity.axis]


def _unchanged(model, value):
    return model


class Windows:
    """The analysis of one `FitConfig` on its windows (see the module docstring): `predicted`
    gives the targets at their samples from a given start, traceable."""

    def __init__(self, cfg: FitConfig):
        self.cfg = cfg
        self.measured = {}
        if cfg.analysis == "simulate" and cfg.initial != "model":
            for w in (*cfg.train, *cfg.heldout):
                self.measured[w] = [measured_start(t, w[0], cfg.initial_span) for t in cfg.targets]

    def start_parameters(self, w, label) -> list[Parameter]:
        """Free start values and rates (SI) of the targets in window `w`, from the measured ones."""
        out = []
        for target, (value, rate) in zip(self.cfg.targets, self.measured[w]):
            unit = "rad" if target.quantity.unit == "angle" else "m"
            out += [Parameter(f"start.{label}.{target.name}", setter=_unchanged, initial=value, unit=unit, prior=(value, START_PRIOR_SD)),
                    Parameter(f"start.{label}.{target.name}_rate", setter=_unchanged, initial=rate, unit=f"{unit}/s",
                              prior=(rate, START_RATE_PRIOR_SD))]  # fmt: skip
        return out

    def state0(self, model, window, start) -> State:
        """The start `State` from `start` ([(value, rate) SI per target]; None: the model's)."""
        if start is None:
            q, qd, _ = jaxmbd.assemble(model, window[0])
            return State(q, qd)
        for k, (target, (value, rate)) in enumerate(zip(self.cfg.targets, start)):
            model = driven(model, target.quantity, Linear(value - rate * window[0], rate), f"start_{k}")
        q, qd, _ = jaxmbd.assemble(model, window[0])
        return State(q, qd)

    def run(self, model, window, start):
        cfg, t0, t1 = self.cfg, window[0], grid_end(window, self.cfg.dt)
        if cfg.analysis == "kinematics":
            return jaxmbd.kinematics(model, t1, cfg.dt, t0=t0, throw=False)
        solver = solver_named(cfg.integrator)
        if isinstance(solver, AbstractFixedStep):  # every fit here differentiates in forward mode
            solver = dataclasses.replace(solver, stage_loop=True)
        return jaxmbd.simulate(model, t1, cfg.dt, t0=t0, state0=self.state0(model, window, start),
                               solver=solver, checks=Checks(cfg.max_violation, cfg.energy_tolerance), throw=False)  # fmt: skip

    def predicted(self, model, window, start=None, span=None):
        """([fitted (k,) SI per target at its samples in `window`, or in its first `span` s],
        solution)."""
        window = window if span is None else (window[0], window[0] + span)
        sol = self.run(model, window, start)
        out = []
        for target in self.cfg.targets:
            t, _ = samples(target, window)
            out.append(jnp.interp(jnp.asarray(t), sol.t, quantity_of(sol.q, target.quantity)))
        return out, sol


def forward_mode_loss(residuals):
    """0.5 |residuals(z)|^2 whose gradient J^T r comes from the forward-mode Jacobian: the
    assembled start state (a Newton loop) has no reverse-mode derivative, and with few
    parameters forward mode is the cheaper one."""

    @jax.custom_vjp
    def loss(z):
        return 0.5 * jnp.sum(residuals(z) ** 2)

    def forward(z):
        r, jac = residuals(z), jax.jacfwd(residuals)(z)
        return 0.5 * jnp.sum(r**2), jac.T @ r

    loss.defvjp(forward, lambda gradient, g: (g * gradient,))
    return loss


def _weighted(cfg: FitConfig, fitted, measured):
    return [math.sqrt(t.weight) * (f / t.factor - jnp.asarray(m / t.factor)) for t, f, m in zip(cfg.targets, fitted, measured)]


class ConfigFit:
    """The fit of a `FitConfig`: `params` (the config's parameters, then, with initial =
    "fitted", each training window's start values and rates), `residuals` z -> (n,), `rows`
    (its data rows) and `groups` (each target's rows over the training windows, the priors with
    the first target's: each has its own residual variance in the standard errors, so that they
    do not depend on the targets' units; None for one target); `starts(z)` the start of each
    training window."""

    def __init__(self, cfg: FitConfig):
        self.cfg, self.windows = cfg, Windows(cfg)
        extra = []
        if cfg.analysis == "simulate" and cfg.initial == "fitted":
            for i, w in enumerate(cfg.train):
                extra += self.windows.start_parameters(w, f"train{i + 1}")
        self.nmodel = len(cfg.params.parameters)
        self.params = ParameterSet(cfg.model, [*cfg.params.parameters, *extra], prior_weight=cfg.params.prior_weight) if extra else cfg.params
        measured = [[samples(t, w)[1] for t in cfg.targets] for w in cfg.train]
        self.rows = sum(len(m) for group in measured for m in group)
        self.groups = None
        if len(cfg.targets) > 1:
            rows, start = [[] for _ in cfg.targets], 0
            for group in measured:
                for k, m in enumerate(group):
                    rows[k].append(np.arange(start, start + len(m)))
                    start += len(m)
            rows[0].append(self.rows + np.arange(self.params.nprior))
            self.groups = [np.concatenate(r) for r in rows]

        def residuals(z):
            model = self.params.apply(None, z)
            terms = []
            for w, start, group in zip(cfg.train, self.starts(z), measured):
                terms += _weighted(cfg, self.windows.predicted(model, w, start)[0], group)
            return jnp.concatenate([*terms, self.params.prior_residuals(z)])

        self.residuals = jaxmbd.jit(residuals)

    def starts(self, z) -> list:
        """[(value, rate) per target, or None for the model's start] per training window."""
        if self.cfg.initial == "model" or self.cfg.analysis != "simulate":
            return [None] * len(self.cfg.train)
        if self.cfg.initial == "measured":
            return [self.windows.measured[w] for w in self.cfg.train]
        v, nt = self.params.split(z)[self.nmodel :], len(self.cfg.targets)
        return [[(v[2 * (i * nt + k)], v[2 * (i * nt + k) + 1]) for k in range(nt)] for i in range(len(self.cfg.train))]

    def run(self, *, out=None, resume=False, progress=True, max_iter=None) -> FitResult:
        """The `FitResult` (`max_iter` overrides [optimizer] max_iter)."""
        cfg, steps = self.cfg, self.cfg.max_iter if max_iter is None else max_iter
        if cfg.method == "lm":
            return least_squares(self.residuals, self.params, max_iter=steps, tol=cfg.tol, out=out, resume=resume, progress=progress,
                                 data_rows=self.rows, groups=self.groups)  # fmt: skip
        return minimize(forward_mode_loss(self.residuals), self.params, optimizer=cfg.method, steps=steps, learning_rate=cfg.learning_rate, tol=cfg.tol,
                        residuals=self.residuals, out=out, resume=resume, progress=progress, groups=self.groups)  # fmt: skip

    def heldout_start(self, model, w):
        """The start of held-out window `w` for `model`: with initial = "fitted", the start values
        and rates fitted to the window's first `initial_span` s only (the parameters held)."""
        if self.cfg.analysis != "simulate" or self.cfg.initial == "model":
            return None
        if self.cfg.initial == "measured":
            return self.windows.measured[w]
        params = ParameterSet(model, self.windows.start_parameters(w, "heldout"))
        head = (w[0], w[0] + self.cfg.initial_span)
        measured = [samples(t, head)[1] for t in self.cfg.targets]
        pairs = lambda v: [(v[2 * k], v[2 * k + 1]) for k in range(len(self.cfg.targets))]

        def residuals(z):
            fitted, _ = self.windows.predicted(model, w, pairs(params.split(z)), self.cfg.initial_span)
            return jnp.concatenate(_weighted(self.cfg, fitted, measured))

        z = least_squares(jaxmbd.jit(residuals), params, max_iter=50, tol=self.cfg.tol, progress=False).z
        return pairs(params.split(jnp.asarray(z)))


def unit_key(unit: str) -> str:
    """A unit as part of a report key: "deg", "mm", "N_m"."""
    return unit.replace(" ", "_")


def evaluate(fit: ConfigFit, result: FitResult) -> tuple[dict[str, Any], list]:
    """(report figures, curves) of the fitted and the initial model on every window: per target
    `train_rmse_<unit>` and `heldout_rmse_<unit>` (a held-out window's samples used for its start,
    its first `initial_span` s, left out); per window its status and failure time."""
    cfg, windows = fit.cfg, fit.windows
    z = jnp.asarray(result.z)
    fitted_model, initial_model = fit.params.apply(None, z), fit.params.apply(None, fit.params.z0)
    starts = dict(zip(cfg.train, fit.starts(z)))
    curves, rows, warnings = [], [], []
    errors = {t.name: {"train": [], "heldout": []} for t in cfg.targets}
    for group, ws in (("train", cfg.train), ("heldout", cfg.heldout)):
        for w in ws:
            start = starts[w] if group == "train" else fit.heldout_start(fitted_model, w)
            fitted, sol = windows.predicted(fitted_model, w, start)
            before, _ = windows.predicted(initial_model, w, windows.measured.get(w))
            status, t_fail = int(sol.status), float(sol.t_fail)
            row: dict[str, Any] = {"set": group, "t0_s": w[0], "t1_s": w[1], "status": RESULTS.messages.get(status, str(status))}
            if status != RESULTS.successful:
                row["t_fail_s"] = t_fail
                what = "failed" if RESULTS.is_failure(status) else "was flagged"
                held = "; its errors hold the last good state" if RESULTS.is_failure(status) else ""
                warnings.append(f"{group} window {w[0]:g}-{w[1]:g} s: the fitted model's run {what} at t = {t_fail:.4g} s "
                                f"({RESULTS.messages.get(status, status)}){held}")  # fmt: skip
            for target, f, f0 in zip(cfg.targets, fitted, before):
                t, m = samples(target, w)
                f, f0, m = (np.asarray(a) / target.factor for a in (f, f0, m))
                scored = t >= w[0] + cfg.initial_span - 1e-12 if group == "heldout" and start is not None else np.ones(len(t), bool)
                errors[target.name][group].append((f - m)[scored])
                row[f"{target.name}_rmse_{unit_key(target.unit)}"] = _rms((f - m)[scored])
                curves.append({"set": group, "window": w, "target": target.name, "unit": target.unit, "time_s": t,
                               "measured": m, "fitted": f, "initial": f0})  # fmt: skip
            rows.append(row)
    targets = {}
    for target in cfg.targets:
        u = unit_key(target.unit)
        entry = {"unit": target.unit, "weight": target.weight, f"train_rmse_{u}": _rms(np.concatenate(errors[target.name]["train"]))}
        if cfg.heldout:
            entry[f"heldout_rmse_{u}"] = _rms(np.concatenate(errors[target.name]["heldout"]))
        targets[target.name] = entry
    return {"targets": targets, "windows": rows, "warnings": warnings + list(result.identifiability)}, curves


def _rms(e) -> float:
    return float(np.sqrt(np.mean(np.square(e)))) if np.size(e) else math.nan


def plot_windows(curves: list, path: str | os.PathLike[str]) -> None:
    """Measured, fitted and initial-model signals per target (rows) and window (columns), a PNG
    written atomically; drawn on a `matplotlib.figure.Figure`, so the caller's backend is left
    as it is."""
    names = list(dict.fromkeys(c["target"] for c in curves))
    windows = list(dict.fromkeys((c["set"], c["window"]) for c in curves))
    fig, axes = figure((3.6 * len(windows), 2.8 * len(names)), len(names), len(windows), squeeze=False)
    axes = np.asarray(axes)
    for c in curves:
        ax = axes[names.index(c["target"]), windows.index((c["set"], c["window"]))]
        ax.plot(c["time_s"], c["measured"], "k.", markersize=3, label="measured")
        ax.plot(c["time_s"], c["fitted"], "C0-", label="fitted")
        ax.plot(c["time_s"], c["initial"], "C3--", linewidth=0.8, label="initial")
        ax.set_title(f"{c['set']} {c['window'][0]:g}-{c['window'][1]:g} s", fontsize=9)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"{c['target']} ({c['unit']})")
    axes[0, -1].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
