"""The swing model class chosen from the training swings alone, by a forecast test.

Each candidate class (`CANDIDATES`, simplest first) is fitted to the first `FORECAST_FRACTION`
of every training swing's samples (from toe-off) and scored by the RMSE of its simulated knee on
the rest of those swings, which the fit has not seen: a swing is a trajectory from toe-off, so
predicting its end from a fit to its beginning is an honest test of how the class extrapolates.
The class with the lowest forecast RMSE is fitted to the whole training swings; a tie goes to the
simpler class. No held-out swing enters the choice, so in leave-one-swing-out cross-validation
the choice is made again in every fold from that fold's training swings.

Why a forecast and not an information criterion: the knee errors of a fitted swing are smooth
(neighbouring samples 10 ms apart are nearly equal), so a residual count overstates the
independent data many times and AIC or BIC reward the extra terms of the passive class whenever
they lower the training error; with two swings per leg there is no third swing for an inner
leave-one-swing-out.
"""

import dataclasses
import os
import pathlib
from collections.abc import Sequence

import numpy as np

from .knee_swing_data import Swing, rms_deg
from .knee_swing_models import MODEL_CLASSES, MultiSwingFit, class_parameters, fit_swings

#: Candidate classes, simplest first (a tie goes to the first).
CANDIDATES = ("linear", "passive")
#: Share of each training swing (samples from toe-off) that the inner fit sees; the rest, the
#: terminal swing's extension towards heel strike, is forecast.
FORECAST_FRACTION = 2.0 / 3.0


def truncated(s: Swing, fraction: float) -> tuple[Swing, int]:
    """`s` with its measured samples cut to the first `fraction` (its drivers kept whole, so the
    same compiled program simulates it), and the number of samples kept.

    **Raises:** `ValueError` when fewer than 5 samples would be kept or none forecast."""
    keep = int(round(fraction * (len(s.time) - 1))) + 1
    if keep < 5 or keep >= len(s.time):
        raise ValueError(f"{s.label}: a forecast fraction {fraction} keeps {keep} of {len(s.time)} samples; it needs at least 5 and one to forecast")
    return dataclasses.replace(s, time=s.time[:keep], knee=s.knee[:keep]), keep


@dataclasses.dataclass(frozen=True)
class AutoClass:
    """The class chosen per set of training swings by the forecast test (module docstring);
    `fit` is the fit of the chosen class to the whole training swings, with the choice in its
    `selection`."""

    fraction: float = FORECAST_FRACTION
    candidates: tuple[str, ...] = CANDIDATES
    name: str = "auto"

    def describe(self) -> str:
        return (f"class chosen from the training swings alone: each of {', '.join(self.candidates)} fitted to the first "
                f"{100 * self.fraction:.0f} % of every training swing, the one forecasting the rest best (RMSE) kept, "
                "a tie to the simpler")  # fmt: skip

    def choose(self, train: Sequence[Swing], *, free: Sequence[str] | None = None, max_iter: int = 60, nsamples: int | None = None,
               out: str | os.PathLike[str] | None = None, resume: bool = False) -> dict:  # fmt: skip
        """The choice on `train` (padded swings): {"chosen", "rule", "forecast_fraction",
        "forecast_rmse_deg" {class: deg}, "fit_rmse_deg" {class: deg, on the samples fitted}};
        `out`: a folder for each candidate's checkpoint (`select-<class>`), which `resume` continues."""
        cut = [truncated(s, self.fraction) for s in train]
        forecast, fitted = {}, {}
        candidates = [c for c in self.candidates if _free_of(c, free, train[0], self.candidates) != []]  # one with nothing free is none
        for name in candidates:
            folder = None if out is None else pathlib.Path(out) / f"select-{name}"
            inner = fit_swings([c for c, _ in cut], MODEL_CLASSES[name], free=_free_of(name, free, train[0], self.candidates), max_iter=max_iter,
                               progress=False, nsamples=nsamples, out=folder, resume=resume)  # fmt: skip
            knees = [inner.predict(s)[0] for s in train]
            forecast[name] = rms_deg(np.concatenate([k[n:] - s.knee[n:] for k, s, (_, n) in zip(knees, train, cut)]))
            fitted[name] = rms_deg(np.concatenate([k[:n] - s.knee[:n] for k, s, (_, n) in zip(knees, train, cut)]))
        chosen = min(candidates, key=lambda name: (forecast[name], self.candidates.index(name)))
        return {"chosen": chosen, "rule": self.describe(), "forecast_fraction": self.fraction, "forecast_rmse_deg": forecast, "fit_rmse_deg": fitted}

    def fit(self, train: Sequence[Swing], *, free: Sequence[str] | None = None, max_iter: int = 60, nsamples: int | None = None,
            out: str | os.PathLike[str] | None = None, resume: bool = False, progress: bool = True) -> MultiSwingFit:  # fmt: skip
        """`fit_swings` of the chosen class on `train`, its checkpoint in `out` and the candidates'
        in `out`/select-<class> (`resume` continues each that has one)."""
        selection = self.choose(train, free=free, max_iter=max_iter, nsamples=nsamples, out=out, resume=resume)
        name = selection["chosen"]
        fit = fit_swings(train, MODEL_CLASSES[name], free=_free_of(name, free, train[0], self.candidates), max_iter=max_iter, nsamples=nsamples,
                         out=out, resume=resume, progress=progress)  # fmt: skip
        return dataclasses.replace(fit, selection=selection)


def _free_of(name: str, free: Sequence[str] | None, s: Swing, candidates: Sequence[str]) -> list[str] | None:
    """The names of `free` for class `name` (all of its own when None): those of another
    candidate that it lacks (the passive terms, for linear) are left out, names no candidate has
    are kept, so that its fit refuses them by name."""
    if free is None:
        return None
    labels = {c: {p.label for p in class_parameters(s, MODEL_CLASSES[c])} for c in candidates}
    others = set().union(*labels.values()) - labels[name]
    return [p for p in free if p not in others]


def summary(rule: str, main: MultiSwingFit, cv: dict) -> dict:
    """The report's `model_selection`: the `rule` ("auto" or the class given), the class of the
    main fit (`chosen`), why, its forecast scores (`selection`, for "auto") and the class of every
    leave-one-swing-out fold (`fold_classes`)."""
    chosen = main.model_class.name
    if main.selection is None:
        why = f"given: --swing-model {rule}"
    else:
        scores = ", ".join(f"{name} {deg:.2f} deg" for name, deg in main.selection["forecast_rmse_deg"].items())
        why = f"lowest forecast RMSE on the last {100 * (1 - main.selection['forecast_fraction']):.0f} % of the training swings: {scores}"
    return {"rule_name": rule, "chosen": chosen, "why": why, "selection": main.selection, "fold_classes": [f["model_class"] for f in cv["folds"]]}
