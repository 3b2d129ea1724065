"""The swing model class chosen from the training swings (jaxmbd.fitting.problems.knee_swing_selection):
the forecast rule on stand-in fits whose forecasts are known, folds whose choice never sees the
held-out swing, the command line's option and report, and the rule on swings made by the engine
from each class with noise."""

import dataclasses
import json
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd import cli
from jaxmbd.fitting import Parameter, ParameterSet
from jaxmbd.fitting.problems import knee_swing, knee_swing_data, knee_swing_models, knee_swing_selection


@pytest.fixture(scope="module")
def swings():
    return knee_swing_models.padded(knee_swing_data.csu_swings())


@dataclasses.dataclass
class StandIn:
    """A fit of class `name` that predicts every swing's measured knee plus `offset(s)` rad."""

    name: str
    offset: Callable[[knee_swing_data.Swing], np.ndarray] = lambda s: 0.0 * s.knee
    selection: dict | None = None

    @property
    def model_class(self):
        return knee_swing_models.MODEL_CLASSES[self.name]

    def predict(self, s):
        return s.knee + self.offset(s), 0


def stand_in_fits(monkeypatch, errors):
    """Replace the inner fits: class `name` forecasts with `errors[name]` rad after the cut and
    fits the kept samples exactly; returns the training swings each inner fit saw."""
    seen = []

    def fake(train, model_class, **kwargs):
        seen.append((model_class.name, [s.label for s in train], [len(s.time) for s in train]))
        kept = len(train[0].time)
        return StandIn(model_class.name, lambda s: np.where(np.arange(len(s.knee)) < kept, 0.0, errors[model_class.name]))

    monkeypatch.setattr(knee_swing_selection, "fit_swings", fake)
    return seen


@pytest.mark.parametrize(("errors", "chosen"), [({"linear": 0.02, "passive": 0.01}, "passive"), ({"linear": 0.01, "passive": 0.02}, "linear"),
                                                ({"linear": 0.01, "passive": 0.01}, "linear")])  # fmt: skip
def test_the_class_forecasting_the_rest_best_is_chosen_a_tie_the_simpler(swings, monkeypatch, errors, chosen):
    seen = stand_in_fits(monkeypatch, errors)
    selection = knee_swing_selection.AutoClass().choose(swings[:1])
    assert selection["chosen"] == chosen
    for name, rad in errors.items():
        assert selection["forecast_rmse_deg"][name] == pytest.approx(np.rad2deg(rad), rel=1e-12)
        assert selection["fit_rmse_deg"][name] == 0.0
    n = len(swings[0].time)
    assert [k for _, _, (k,) in seen] == [int(round(2.0 / 3.0 * (n - 1))) + 1] * 2  # the inner fits see the first two thirds only


def test_every_fold_chooses_from_its_own_training_swings(swings, monkeypatch):
    """In leave-one-swing-out, the choice of each fold sees that fold's training swings and never
    the held-out one, and the fold reports the class it chose."""
    three = list(swings) + [dataclasses.replace(swings[0], label="third")]
    chooser = knee_swing_selection.AutoClass()
    choices = {}

    def choose(train, **kwargs):
        labels = tuple(s.label for s in train)
        choices[labels] = "passive" if "third" in labels else "linear"
        return {"chosen": choices[labels], "forecast_rmse_deg": {}, "forecast_fraction": chooser.fraction}

    monkeypatch.setattr(knee_swing_selection.AutoClass, "choose", lambda self, train, **kw: choose(train, **kw))
    monkeypatch.setattr(knee_swing_selection, "fit_swings", lambda train, model_class, **kw: StandIn(model_class.name, lambda s: 0.0 * s.knee))
    monkeypatch.setattr(knee_swing_models, "heldout_figures", lambda fit, s: {"heldout": s.label, "model_class": fit.model_class.name,
                        "rmse_deg": 0.0, "replay_rmse_deg": 0.0, "pendulum_rmse_deg": 0.0, "train_rmse_deg": 0.0})  # fmt: skip
    cv = knee_swing_models.leave_one_out(three, chooser)
    for fold in cv["folds"]:
        trained = next(t for t in choices if fold["heldout"] not in t and len(t) == 2)
        assert fold["model_class"] == choices[trained]
    assert all(len(t) == 2 for t in choices) and len(choices) == 3
    assert cv["model_class"] == "auto"


def test_free_passive_terms_leave_the_linear_candidate_its_own(swings, monkeypatch):
    """`--free` naming passive terms: the linear candidate fits the names it has, and none
    when it has none of them (then it is no candidate); a name no class has reaches the fit."""
    seen = stand_in_fits(monkeypatch, {"linear": 0.01, "passive": 0.02})
    monkeypatch.setattr(knee_swing_selection, "fit_swings", lambda train, model_class, free=None, **kw: seen.append((model_class.name, free))
                        or StandIn(model_class.name))  # fmt: skip
    knee_swing_selection.AutoClass().choose(swings[:1], free=["forces.knee.k", "forces.knee.g_hip"])
    assert seen == [("linear", ["forces.knee.k"]), ("passive", ["forces.knee.k", "forces.knee.g_hip"])]
    seen.clear()
    assert knee_swing_selection.AutoClass().choose(swings[:1], free=["forces.knee.g_hip"])["chosen"] == "passive"
    assert seen == [("passive", ["forces.knee.g_hip"])]
    seen.clear()
    knee_swing_selection.AutoClass().choose(swings[:1], free=["bodies.knee.mass"])
    assert seen[0] == ("linear", ["bodies.knee.mass"])


def test_forecast_fraction_that_leaves_nothing_to_forecast_is_refused(swings):
    with pytest.raises(ValueError, match="keeps .* samples; it needs at least 5 and one to forecast"):
        knee_swing_selection.truncated(swings[0], 1.0)


def test_joint_problem_refuses_auto(tmp_path, capsys):
    assert cli.main(["fit", "--problem", "joint", "--swing-model", "auto", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "--swing-model auto chooses the class from the training swings" in capsys.readouterr().err


def test_summary_names_the_class_and_why():
    picked = StandIn("passive", selection={"chosen": "passive", "forecast_fraction": 2.0 / 3.0, "forecast_rmse_deg": {"linear": 2.0, "passive": 1.0}})
    cv = {"folds": [{"model_class": "linear"}, {"model_class": "passive"}]}
    auto = knee_swing_selection.summary("auto", picked, cv)  # pyright: ignore[reportArgumentType]
    assert auto["chosen"] == "passive" and auto["fold_classes"] == ["linear", "passive"]
    assert auto["why"] == "lowest forecast RMSE on the last 33 % of the training swings: linear 2.00 deg, passive 1.00 deg"
    given = knee_swing_selection.summary("linear", StandIn("linear"), cv)  # pyright: ignore[reportArgumentType]
    assert given["chosen"] == "linear" and given["why"] == "given: --swing-model linear" and given["selection"] is None


@pytest.mark.slow  # two compilations (tens of seconds)
@pytest.mark.parametrize("argv", [[], ["--swing-model", "linear"]])
def test_cli_report_says_which_class_and_why(tmp_path, argv):
    """`jaxmbd fit` chooses the class by default (auto) and takes the one given; the report says
    which, why, and the class of every leave-one-swing-out fold."""
    free = "forces.knee.k,forces.knee.c,forces.knee.theta0"
    assert cli.main(["fit", "--out", str(tmp_path), "--max-iter", "3", "--no-progress", "--free", free, *argv]) == 0
    report = json.loads((tmp_path / "fit_report.json").read_text())
    selection = report["model_selection"]
    folds = report["leave_one_swing_out"]["folds"]
    assert [f["model_class"] for f in folds] == selection["fold_classes"]
    assert report["model_class"].startswith(selection["chosen"])
    if argv:
        assert selection == {"rule_name": "linear", "chosen": "linear", "why": "given: --swing-model linear", "selection": None,
                             "fold_classes": ["linear", "linear"]}  # fmt: skip
    else:
        assert selection["rule_name"] == "auto" and selection["chosen"] in ("linear", "passive")
        assert set(selection["selection"]["forecast_rmse_deg"]) == {"linear", "passive"}
        assert all("selection" in f for f in folds)


#: Knee terms of the synthetic swings (the passive ones: the recovery test's of test_knee_swing_models).
TRUTH = {
    "linear": {"forces.knee.k": 6.0, "forces.knee.c": 0.25, "forces.knee.theta0": 0.8},
    "passive": {"forces.knee.k": 6.0, "forces.knee.c": 0.25, "forces.knee.theta0": 0.8, "forces.knee.k1": 12.0, "forces.knee.k2": 7.0,
                "forces.knee.k3": 7.16, "forces.knee.k4": 2.84, "forces.knee.g_hip": 0.45, "forces.knee.g_ankle": 1.1},
}  # fmt: skip


#: Noise of the synthetic knee angles (deg): the measured swings' training RMSE (0.13-0.27 deg).
NOISE_DEG = 0.15


def synthetic(s, name, seed):
    """Swing `s` with its knee flexion made by the engine from class `name` at `TRUTH` and
    `NOISE_DEG` of white noise after toe-off."""
    c = knee_swing_models.MODEL_CLASSES[name]
    model = knee_swing_models.class_model(s, c, knee_swing_models.References.of([s]))
    for path, value in TRUTH[name].items():
        model = ParameterSet(model, [Parameter(path)]).apply(model, jnp.asarray([value]))
    knee, status = knee_swing.simulate_knee(model, s)
    assert int(status) == jaxmbd.RESULTS.successful
    noise = np.deg2rad(NOISE_DEG) * np.random.default_rng(seed).standard_normal(len(s.time) - 1)
    return dataclasses.replace(s, knee=np.asarray(knee) + np.concatenate([[0.0], noise]), label=f"{name} synthetic")


@pytest.mark.slow  # two fits of each class (a minute or more)
def test_synthetic_passive_swing_selects_passive(swings):
    """One training swing made by the engine from the passive class (`NOISE_DEG` of noise): the
    forecast test picks passive, which forecasts the rest of the swing within 1 deg."""
    data = synthetic(swings[0], "passive", seed=3)
    selection = knee_swing_selection.AutoClass().choose([data], nsamples=max(len(s.time) for s in swings))
    assert selection["chosen"] == "passive", selection
    assert selection["forecast_rmse_deg"]["passive"] <= 1.0, selection


@pytest.mark.slow  # four fits (a minute or more)
def test_synthetic_linear_swing_is_not_over_fitted(swings):
    """Swings made by the engine from the linear class (`NOISE_DEG` of noise): the class the
    forecast test picks on the first predicts the second within 0.25 deg of the linear class
    fitted to the same swing. Reached: it picks passive (forecast of the last third 0.45 deg
    against linear's 0.53), which predicts the second swing to 0.39 deg against linear's 0.17 deg:
    the rule does not find the class that made these data, and costs 0.22 deg of the margin."""
    nsamples = max(len(s.time) for s in swings)
    train, heldout = synthetic(swings[0], "linear", seed=3), synthetic(swings[1], "linear", seed=4)
    auto = knee_swing_selection.AutoClass().fit([train], nsamples=nsamples, progress=False)
    linear = knee_swing_models.fit_swings([train], knee_swing_models.MODEL_CLASSES["linear"], nsamples=nsamples, progress=False)
    error = {name: knee_swing_data.rms_deg(fit.predict(heldout)[0] - heldout.knee) for name, fit in (("auto", auto), ("linear", linear))}
    assert error["auto"] <= error["linear"] + 0.25, (error, auto.selection)
