"""Swing-knee model classes fitted to several swings at once, and leave-one-swing-out
cross-validation over all swings of a trial.

A model class says which terms the swing model (`knee_swing.swing_model`: thigh prescribed, shank and
foot free about the knee) has:

- `own_initial_state`: each swing starts from its own measured knee angle and rate at toe-off
  (else from the mean of the training swings', the same for every swing);
- `exponential`: the knee's double-exponential joint-limit moments (`passive_knee`, Riener and
  Edrich 1999) beside the linear spring-damper;
- `ankle`: the measured ankle angle of each stride is prescribed (else the foot is held at the
  training swings' mean angle to the shank);
- `coupling`: the hip (thigh) and ankle angles move the knee spring's rest angle, as the
  bi-articular muscles do (`passive_knee`).

One `ParameterSet` is shared by all swings: each swing has its own model (its drivers, initial
state and segments), and the fitted values are put into every one of them. The residuals are the
knee-angle errors (deg) of all training swings after toe-off, plus the priors.
"""

import dataclasses
import os
import pathlib
from collections.abc import Callable, Sequence
from typing import Protocol

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import ArrayLike, Float

import jaxmbd
from jaxmbd import Spline

from ..optimize import least_squares, resumable
from ..params import Parameter, ParameterSet
from ..result import FitResult
from . import knee_swing
from .passive_knee import RIENER_EDRICH, PassiveKnee, with_passive_knee
from .knee_swing_data import Swing, replay, rms_deg

#: Prior standard deviation of the joint-limit terms (fraction of the published value) and of
#: the rest-angle couplings (rad/rad): R&E's ten subjects spread about this much.
LIMIT_PRIOR_SD = 0.5
COUPLING_PRIOR_SD = 0.3


@dataclasses.dataclass(frozen=True)
class SwingModelClass:
    """The terms of a swing model (see the module docstring)."""

    name: str
    own_initial_state: bool = True
    exponential: bool = False
    ankle: bool = True
    coupling: bool = False

    def describe(self) -> str:
        terms = ["knee angle and rate at toe-off: " + ("each swing's own" if self.own_initial_state else "mean of the training swings"),
                 "linear knee spring-damper" + (" with the double-exponential joint limits (Riener and Edrich 1999)" if self.exponential else ""),
                 "ankle angle: " + ("measured, prescribed" if self.ankle else "held at the training swings' mean")]  # fmt: skip
        if self.coupling:
            terms.append("the knee spring's rest angle moves with the thigh and ankle angles (bi-articular coupling, Riener and Edrich 1999)")
        return "; ".join(terms)


MODEL_CLASSES = {
    "linear": SwingModelClass("linear"),
    "passive": SwingModelClass("passive", exponential=True, coupling=True),
}
#: The ablation: each class adds one term to the one before.
ABLATION = (
    SwingModelClass("linear spring-damper", own_initial_state=False, ankle=False),
    SwingModelClass("+ per-swing initial states", ankle=False),
    SwingModelClass("+ passive exponential terms", exponential=True, ankle=False),
    SwingModelClass("+ ankle input", exponential=True),
    SwingModelClass("+ hip and ankle coupling", exponential=True, coupling=True),
)


@dataclasses.dataclass(frozen=True)
class References:
    """What the training swings fix for every swing: mean knee angle (rad) and rate (rad/s) at
    toe-off, mean thigh and ankle angles (rad) and mean knee flexion (rad)."""

    knee0: float
    rate0: float
    thigh: float
    ankle: float
    knee: float

    @classmethod
    def of(cls, swings: Sequence[Swing]) -> "References":
        mean = lambda f: float(np.mean([f(s) for s in swings]))
        return cls(mean(lambda s: s.knee[0]), mean(lambda s: s.knee_rate0), mean(lambda s: np.mean(s.thigh_angle)),
                   mean(lambda s: np.mean(s.ankle)), mean(lambda s: np.mean(s.knee)))  # fmt: skip


def class_model(s: Swing, model_class: SwingModelClass, refs: References) -> jaxmbd.Model:
    """The model of swing `s` with the terms of `model_class` (knee force `knee`)."""
    if not model_class.own_initial_state:
        s = dataclasses.replace(s, knee=np.concatenate([[refs.knee0], s.knee[1:]]), knee_rate0=refs.rate0)
    if not model_class.ankle:
        s = dataclasses.replace(s, ankle=np.full_like(s.ankle, refs.ankle))
    model = knee_swing.swing_model(s, k=1.0, c=0.1, theta0=refs.knee)
    if model_class.exponential or model_class.coupling:
        model = with_passive_knee(model, "foot", exponential=model_class.exponential, coupling=model_class.coupling,
                                  hip_ref=refs.thigh, ankle_ref=refs.ankle)  # fmt: skip
    return model


def class_parameters(s: Swing, model_class: SwingModelClass, free: Sequence[str] | None = None) -> list[Parameter]:
    """`knee_swing.default_parameters` (segments with priors, k, c, theta0) and, for the passive
    terms, k1..k4 (log, prior: the published value, sd `LIMIT_PRIOR_SD` of it) and the couplings
    g_hip, g_ankle (prior: published, sd `COUPLING_PRIOR_SD`); `free` keeps only the named."""
    params = knee_swing.default_parameters(s)
    if model_class.exponential:
        for key in ("k1", "k2", "k3", "k4"):
            value, unit = RIENER_EDRICH[key]
            params.append(Parameter(f"forces.knee.{key}", transform="log", unit=unit, prior=(value, LIMIT_PRIOR_SD * value)))
    if model_class.coupling:
        for key in ("g_hip", "g_ankle"):
            value, unit = RIENER_EDRICH[key]
            params.append(Parameter(f"forces.knee.{key}", unit=unit, prior=(value, COUPLING_PRIOR_SD)))
    return knee_swing.select_free(params, free, f"the {model_class.name} swing model")


def padded(swings: Sequence[Swing]) -> list[Swing]:
    """The swings with their driver knots extended at the end to one common count (each
    spline's own end cubic, so the drivers are unchanged), so that every swing of a trial is
    simulated for the same number of samples by one compiled program.

    **Raises:** `ValueError` when the swings are not sampled at one rate."""
    steps = [s.duration / (len(s.time) - 1) for s in swings]
    if max(steps) - min(steps) > 1e-6 * min(steps):
        raise ValueError(f"the swings are sampled at different rates ({sorted(set(np.round(steps, 9)))} s)")
    need = max(len(s.time) for s in swings)
    count = max(len(s.knots) + need - len(s.time) for s in swings)
    out = []
    for s in swings:
        extra = count - len(s.knots)
        times = s.knots[-1] + steps[0] * np.arange(1, extra + 1)
        grow = lambda v: np.concatenate([v, np.asarray(Spline(s.knots, v)(jnp.asarray(times))[0]) if extra else v[:0]])
        knots = np.concatenate([s.knots, times])
        hip = np.column_stack([grow(s.hip[:, 0]), grow(s.hip[:, 1])])
        out.append(dataclasses.replace(s, knots=knots, hip=hip, thigh_angle=grow(s.thigh_angle), ankle=grow(s.ankle)))
    return out


@dataclasses.dataclass(frozen=True)
class Program:
    """The compiled knee residuals of one model class on swings of `nsamples` samples `dt` s
    apart: `residuals(z, models, measured, mask)`, models stacked (b, ...), measured and mask
    (b, nsamples - 1); (b (nsamples - 1) + nprior,) deg, NaN rows for a failed simulation."""

    residuals: Callable[..., jax.Array]
    nsamples: int
    dt: float


_PROGRAMS = {}
#: The knee terms that the unfitted pendulum has at zero (log parameters: z = -inf).
UNFITTED_ZERO = ("k", "c", "torque", "k1", "k3", "g_hip", "g_ankle")


def program(params: ParameterSet, nsamples: int, dt: float) -> Program:
    """The `Program` of `params` (cached by names, transforms and priors: folds and
    predictions of one trial share one compilation)."""
    key = (tuple((p.label, p.path, str(p.transform), p.prior) for p in params.parameters), nsamples, round(dt, 12))
    if key not in _PROGRAMS:
        t1 = (nsamples - 1) * dt

        def knee(model):
            sol = jaxmbd.simulate(model, t1, dt / knee_swing.SUBSTEPS, save_every=knee_swing.SUBSTEPS, solver=knee_swing.SOLVER, throw=False)
            return sol.q[:, 0, 2] - sol.q[:, 1, 2], sol.status

        def residuals(z, models, measured, mask):
            knees, status = jax.vmap(lambda m: knee(params.apply(m, z)))(models)
            err = (knees[:, 1:] - measured) * mask / np.deg2rad(1.0)
            err = jnp.where(jaxmbd.RESULTS.is_failure(status)[:, None], jnp.nan, err)
            return jnp.concatenate([err.reshape(-1), params.prior_residuals(z)])

        _PROGRAMS[key] = Program(jaxmbd.jit(residuals), nsamples, dt)
    return _PROGRAMS[key]


def stack_models(models: Sequence[jaxmbd.Model]) -> jaxmbd.Model:
    """The models' leaves stacked along a new leading axis (b, ...), as `Program.residuals` takes them."""
    return jax.tree.map(lambda *leaves: jnp.stack(leaves), *models)


def measured_knees(swings: Sequence[Swing], nsamples: int) -> tuple[jax.Array, jax.Array]:
    """Measured knee (b, nsamples - 1) rad after toe-off, zero-padded, and its 0/1 mask."""
    measured = np.zeros((len(swings), nsamples - 1))
    mask = np.zeros_like(measured)
    for i, s in enumerate(swings):
        measured[i, : len(s.knee) - 1] = s.knee[1:]
        mask[i, : len(s.knee) - 1] = 1.0
    return jnp.asarray(measured), jnp.asarray(mask)


@dataclasses.dataclass
class MultiSwingFit:
    """A fit of one model class to `train` swings (padded): the `FitResult`, its
    `ParameterSet`, the `References` of the training swings and the compiled `Program`;
    `selection`: how the class was chosen, when it was (`knee_swing_selection`)."""

    result: FitResult
    params: ParameterSet
    model_class: SwingModelClass
    refs: References
    train: tuple
    program: Program
    selection: dict | None = None

    def predict(self, s: Swing) -> tuple[np.ndarray, int]:
        """Simulated knee flexion (n,) rad of swing `s` (padded like the training swings) with
        the fitted values, and its status code (`jaxmbd.RESULTS`)."""
        return self.curve(s, jnp.asarray(self.result.z))

    def curve(self, s: Swing, z: Float[ArrayLike, " p"], model: jaxmbd.Model | None = None) -> tuple[np.ndarray, int]:
        """Knee flexion (n,) rad of `s` with parameters z (or of `model` as it is), and status."""
        model = class_model(s, self.model_class, self.refs) if model is None else model
        batch = [model] + [class_model(t, self.model_class, self.refs) for t in self.train[1:]]
        n = self.program.nsamples
        r = np.asarray(self.program.residuals(z, stack_models(batch), jnp.zeros((len(batch), n - 1)), jnp.ones((len(batch), n - 1))))
        first = np.asarray(model.q0)
        knee = np.concatenate([[first[0, 2] - first[1, 2]], np.deg2rad(r[: n - 1])])[: len(s.time)]
        if np.all(np.isfinite(knee)):
            return knee, int(jaxmbd.RESULTS.successful)
        _, status = knee_swing.simulate_knee(self.params.apply(model, jnp.asarray(z)), s)  # the failure's own status
        return knee, int(status)

    def pendulum(self, s: Swing) -> np.ndarray:
        """The unfitted pendulum's knee flexion (n,) rad on `s`: anthropometric segments, no
        knee moment."""
        model = knee_swing.swing_model(s, k=0.0, c=0.0)
        if any(isinstance(f, PassiveKnee) for f in class_model(s, self.model_class, self.refs).forces):
            model = with_passive_knee(model, "foot", exponential=False, coupling=False)
        z = np.asarray(self.params.z0, float).copy()
        for i, p in enumerate(self.params.parameters):  # every free knee term at zero, the segments at their priors
            if p.path.split(".")[-1] in UNFITTED_ZERO:
                z[i] = -np.inf if p.transform == "log" else 0.0
        knee, _ = self.curve(s, jnp.asarray(z), model=model)
        return knee


def fit_swings(
    train: Sequence[Swing],
    model_class: SwingModelClass,
    *,
    free: Sequence[str] | None = None,
    max_iter: int = 60,
    out: str | os.PathLike[str] | None = None,
    resume: bool = False,
    progress: bool = True,
    nsamples: int | None = None,
) -> MultiSwingFit:
    """Fit `model_class` to all `train` swings at once (shared parameters, each swing with its
    own drivers and initial state), Levenberg-Marquardt from the best knee spring-damper of
    `knee_swing.GRID`. Swings of one trial should be `padded` together first, so that every fold of
    `leave_one_out` reuses one compiled program; `nsamples` (default: the longest training
    swing's) is how many samples it simulates, at least those of every swing it will predict.
    `out`: the checkpoint folder; `resume` continues from its checkpoint where there is one (else
    the fit starts afresh)."""
    train = tuple(train)
    resume = resumable(out, resume)
    refs = References.of(train)
    models = [class_model(s, model_class, refs) for s in train]
    params = ParameterSet(models[0], class_parameters(train[0], model_class, free))
    nsamples = max([len(s.time) for s in train] + [nsamples or 0])
    prog = program(params, nsamples, train[0].duration / (len(train[0].time) - 1))
    args = (stack_models(models), *measured_knees(train, nsamples))
    z0 = None if resume else knee_swing.grid_start(params, lambda z: prog.residuals(z, *args))
    rows = len(train) * (nsamples - 1)  # the data block, zero rows of the padding included
    result = least_squares(prog.residuals, params, args=args, z0=z0, max_iter=max_iter, out=out, resume=resume, progress=progress, data_rows=rows)
    return MultiSwingFit(result, params, model_class, refs, train, prog)


def nearest_replay(train: Sequence[Swing], target: Swing) -> tuple[np.ndarray, str]:
    """The time-normalised replay (rad) of the training swing closest to `target` (RMS), and
    that swing's label: the strictest replay baseline."""
    curves = [(rms_deg(replay(s, target) - target.knee), replay(s, target), s.label) for s in train]
    _, curve, label = min(curves, key=lambda c: c[0])
    return curve, label


def heldout_figures(fit: MultiSwingFit, s: Swing) -> dict:
    """Error figures (deg) of `fit` on swing `s`, with the unfitted pendulum and the nearest
    replay of a training swing."""
    knee, status = fit.predict(s)
    pendulum = fit.pendulum(s)
    curve, source = nearest_replay(fit.train, s)
    err = knee - s.knee
    chosen = {} if fit.selection is None else {"selection": fit.selection}
    return {
        "heldout": s.label,
        "model_class": fit.model_class.name,
        **chosen,
        "rmse_deg": rms_deg(err),
        "max_error_deg": float(np.rad2deg(np.max(np.abs(err)))),
        "status": status,
        "pendulum_rmse_deg": rms_deg(np.asarray(pendulum) - s.knee),
        "replay_rmse_deg": rms_deg(curve - s.knee),
        "replay_of": source,
        "train_rmse_deg": rms_deg(np.concatenate([fit.predict(t)[0] - t.knee for t in fit.train])),
    }


class ClassChooser(Protocol):
    """A rule that picks the model class from training swings (`knee_swing_selection.AutoClass`)."""

    @property
    def name(self) -> str: ...

    def describe(self) -> str: ...

    def fit(self, train: Sequence[Swing], *, free: Sequence[str] | None = None, max_iter: int = 60, nsamples: int | None = None,
            out: str | os.PathLike[str] | None = None, resume: bool = False, progress: bool = True) -> MultiSwingFit: ...  # fmt: skip


def leave_one_out(
    swings: Sequence[Swing],
    model_class: "SwingModelClass | ClassChooser",
    *,
    free: Sequence[str] | None = None,
    max_iter: int = 60,
    done: dict[int, MultiSwingFit] | None = None,
    progress: bool = False,
    out: str | os.PathLike[str] | None = None,
    resume: bool = False,
) -> dict:
    """Leave-one-swing-out cross-validation: for each swing, `fit_swings` on all the others and
    the figures on it (`heldout_figures`); a `ClassChooser` makes its choice in each fold from
    that fold's training swings. `done` maps a held-out swing's index to a `MultiSwingFit`
    already made without it (reused). `out`: a folder with one checkpoint folder per fold
    (`fold-<i>`, the fit's own under it), which `resume` continues. Returns the folds and their
    means."""
    if len(swings) < 2:
        raise ValueError(f"leave-one-swing-out needs two swings or more, got {len(swings)}")
    swings = padded(swings)
    nsamples = max(len(s.time) for s in swings)
    folds = []
    for i, s in enumerate(swings):
        others = [t for j, t in enumerate(swings) if j != i]
        fit = (done or {}).get(i)
        if fit is None:
            folder = None if out is None else pathlib.Path(out) / f"fold-{i}"
            if isinstance(model_class, SwingModelClass):
                fit = fit_swings(others, model_class, free=free, max_iter=max_iter, progress=progress, nsamples=nsamples, out=folder, resume=resume)
            else:
                fit = model_class.fit(others, free=free, max_iter=max_iter, progress=progress, nsamples=nsamples, out=folder, resume=resume)
        folds.append(heldout_figures(fit, s))
    mean = lambda key: float(np.mean([f[key] for f in folds]))
    return {"model_class": model_class.name, "terms": model_class.describe(), "folds": folds,
            "mean_heldout_rmse_deg": mean("rmse_deg"), "mean_replay_rmse_deg": mean("replay_rmse_deg"),
            "mean_pendulum_rmse_deg": mean("pendulum_rmse_deg"), "mean_train_rmse_deg": mean("train_rmse_deg")}  # fmt: skip


def ablation(swings: Sequence[Swing], classes: Sequence[SwingModelClass] = ABLATION, *, max_iter: int = 60,
             out: str | os.PathLike[str] | None = None, resume: bool = False) -> list[dict]:  # fmt: skip
    """`leave_one_out` of each class in turn, with how much each term removes from the mean
    held-out RMSE of the class before it (deg, positive: the term helps); `out`: a folder with
    one checkpoint folder per class (`ablation-<k>`), which `resume` continues."""
    rows, before = [], None
    for k, model_class in enumerate(classes):
        folder = None if out is None else pathlib.Path(out) / f"ablation-{k}"
        cv = leave_one_out(swings, model_class, max_iter=max_iter, out=folder, resume=resume)
        cv["removed_deg"] = None if before is None else before - cv["mean_heldout_rmse_deg"]
        before = cv["mean_heldout_rmse_deg"]
        rows.append(cv)
    return rows


def main_figures(fit: MultiSwingFit, heldout: Swing) -> tuple[dict, dict]:
    """The report figures (deg) of the fit on its training swings and on `heldout`, with the
    keys and goals of `knee_swing.evaluate`, and the curves (rad) that `knee_swing.plot_swings` draws."""
    curves = {}
    for tag, s in (("train", fit.train[0]), ("heldout", heldout)):
        knee, status = fit.predict(s)
        curves[tag] = {"time_s": s.time, "elapsed_s": s.elapsed, "measured": s.knee, "fitted": knee, "pendulum": fit.pendulum(s), "status": status}
    curves["heldout"]["replay"], _ = nearest_replay(fit.train, heldout)
    train_err = np.concatenate([fit.predict(s)[0] - s.knee for s in fit.train])
    return knee_swing.report_figures(curves, train_err, np.concatenate([fit.pendulum(s) - s.knee for s in fit.train])), curves
