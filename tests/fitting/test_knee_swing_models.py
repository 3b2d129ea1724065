"""Swing model classes (jaxmbd.fitting.problems.passive_knee, knee_swing_models): the passive knee
moment against Riener and Edrich's published formula and its own potential, the passive model
with its extra terms off against the linear spring-damper, the energy balance with the moving
rest angle, leave-one-swing-out folds that never see the held-out swing, and synthetic recovery."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd.fitting import Parameter, ParameterSet
from jaxmbd.fitting.problems import passive_knee, knee_swing, knee_swing_data, knee_swing_models

from helpers import weakly_determined


@pytest.fixture(scope="module")
def swings():
    return knee_swing_models.padded(knee_swing_data.csu_swings())


def knee_force(coupling=True):
    """A `PassiveKnee` with the published values and a linear spring, bodies thigh 1, shank 2, foot 3."""
    v = {k: jnp.asarray(val) for k, (val, _) in passive_knee.RIENER_EDRICH.items()}
    if not coupling:
        v["g_hip"] = v["g_ankle"] = jnp.asarray(0.0)
    a = jnp.asarray
    spring = jaxmbd.RotationalSpringDamper("knee", 1, 2, a(3.0), a(0.4), a(0.6), a(0.2))
    return passive_knee.PassiveKnee("knee", spring, 3, v["k1"], v["k2"], v["theta1"], v["k3"], v["k4"], v["theta2"], v["g_hip"],
                                    v["g_ankle"], a(0.3), a(-0.1))  # fmt: skip


def state(theta, thigh=0.5, ankle=0.2, rates=(0.0, 0.0, 0.0)):
    """Augmented q, qd (4, 3): ground, thigh at `thigh`, shank at thigh - theta, foot at shank + ankle."""
    q = jnp.zeros((4, 3)).at[1, 2].set(thigh).at[2, 2].set(thigh - theta).at[3, 2].set(thigh - theta + ankle)
    return q, jnp.zeros((4, 3)).at[1:, 2].set(jnp.asarray(rates))


def test_joint_limits_are_riener_and_edrich_in_degrees():
    """k1 exp(-k2 (theta - theta1)) - k3 exp(-k4 (theta2 - theta)) with the module's values equals
    R&E's knee-only terms exp(2.220 - 0.150 phi_K) - exp(-3.971 + 0.0495 phi_K), phi_K in deg."""
    force = knee_force()
    for deg in (-5.0, 0.0, 10.0, 40.0, 70.0, 110.0):
        published = np.exp(2.220 - 0.150 * deg) - np.exp(-3.971 + 0.0495 * deg)
        np.testing.assert_allclose(float(force.limits(jnp.deg2rad(deg))), published, rtol=1e-12, err_msg=f"joint limits at {deg} deg")


def test_couplings_are_the_ratios_of_riener_and_edrich_first_term():
    """R&E's first knee term exp(1.800 - 0.0352 phi_K + 0.0217 phi_H - 0.0460 phi_A) is constant
    along knee = hip * g_hip and knee = -ankle_plantar * g_ankle: its gradient fixes the ratios."""
    term = lambda k, h, a: jnp.exp(1.800 - 0.0352 * k + 0.0217 * h - 0.0460 * a)
    dk, dh, da = jax.grad(term, argnums=(0, 1, 2))(20.0, 10.0, 5.0)
    force = knee_force()
    np.testing.assert_allclose(float(force.g_hip), float(-dh / dk), rtol=1e-12)
    np.testing.assert_allclose(float(force.g_ankle), float(da / dk), rtol=1e-12)  # R&E's ankle: plantarflexion positive


def test_moment_is_minus_the_potential_slope_and_acts_on_thigh_and_shank():
    force = knee_force()
    for theta in (0.05, 0.4, 1.1):
        q, qd = state(theta)
        gen = force.generalized(q, qd, 0.0)
        m = float(force.moment(q, qd))
        np.testing.assert_allclose([float(gen[1, 2]), float(gen[2, 2])], [m, -m], rtol=1e-14)
        assert float(jnp.abs(gen[3]).max()) == 0.0 and float(jnp.abs(gen[:, :2]).max()) == 0.0
        # the elastic part at rest against a central finite difference of the potential in theta
        h = 1e-6
        v = lambda t: float(force.potential(state(t)[0]))
        fd = -(v(theta + h) - v(theta - h)) / (2 * h)
        q_rest, _ = state(theta)
        elastic = float(force.moment(q_rest, jnp.zeros((4, 3))) - force.torque)
        # d/dtheta of V with thigh and ankle held: the shank turns, the foot with it
        np.testing.assert_allclose(fd, elastic, rtol=1e-7, atol=1e-9, err_msg=f"-dV/dtheta at {theta} rad")


def test_moment_slope_against_finite_differences():
    force = knee_force()
    m = lambda theta: force.moment(*state(theta, rates=(0.3, -1.0, 0.5)))
    for theta in (0.1, 0.8):
        h = 1e-6
        fd = (float(m(theta + h)) - float(m(theta - h))) / (2 * h)
        np.testing.assert_allclose(float(jax.grad(m)(theta)), fd, rtol=1e-7)


@pytest.mark.slow  # a long study (tens of seconds): run by scripts/slow-tests
def test_passive_terms_off_is_the_linear_spring_damper(swings):
    """With k1 = k3 = 0 and no coupling the passive knee is the linear spring-damper: the same
    swing, simulated by the engine, to round-off."""
    s = swings[0]
    linear = knee_swing.swing_model(s, k=4.0, c=0.3, theta0=0.7)
    passive = passive_knee.with_passive_knee(linear, "foot", exponential=False, coupling=False)
    assert isinstance(passive.forces[0], passive_knee.PassiveKnee)
    a, _ = knee_swing.simulate_knee(linear, s)
    b, _ = knee_swing.simulate_knee(passive, s)
    np.testing.assert_allclose(np.asarray(b), np.asarray(a), atol=1e-12)


@pytest.mark.slow  # a study (10 s): one swing simulated with every passive term on
def test_energy_balance_holds_with_the_moving_rest_angle(swings):
    """The engine's energy balance (kinetic + potential - work of drivers, damper and the moving
    rest angle) closes on a swing with every passive term on: status successful, not energy drift.
    Slow; the default `test_moment_is_minus_the_potential_slope_and_acts_on_thigh_and_shank` keeps
    the potential the balance rests on."""
    s = swings[0]
    model = passive_knee.with_passive_knee(knee_swing.swing_model(s, k=4.0, c=0.3, theta0=0.7), "foot", hip_ref=float(np.mean(s.thigh_angle)),
                                           ankle_ref=float(np.mean(s.ankle)))  # fmt: skip
    knee, status = knee_swing.simulate_knee(model, s)
    assert int(status) == jaxmbd.RESULTS.successful, jaxmbd.RESULTS.messages[int(status)]
    assert np.all(np.isfinite(np.asarray(knee)))


def test_with_passive_knee_names_a_missing_spring(swings):
    model = knee_swing.swing_model(swings[0])
    with pytest.raises(ValueError, match="no rotational spring-damper 'hip'"):
        passive_knee.with_passive_knee(model, "foot", name="hip")


def test_padding_keeps_the_drivers(swings):
    raw = knee_swing_data.csu_swings()
    for s, p in zip(raw, swings):
        assert len(p.knots) == len(swings[0].knots)
        t = jnp.asarray(s.knots)
        for a, b in ((s.thigh_angle, p.thigh_angle), (s.ankle, p.ankle), (s.hip[:, 1], p.hip[:, 1])):
            np.testing.assert_allclose(np.asarray(jaxmbd.Spline(p.knots, b)(t)[0]), a, atol=1e-10)


def test_leave_one_out_never_trains_on_the_held_out_swing(swings, monkeypatch):
    """Each fold fits on all the other swings and on none of the held-out one's data."""
    seen = []

    def fake_fit(train, model_class, **kwargs):
        seen.append(tuple(s.label for s in train))
        return train

    monkeypatch.setattr(knee_swing_models, "fit_swings", fake_fit)
    monkeypatch.setattr(knee_swing_models, "heldout_figures", lambda fit, s: {"heldout": s.label, "train": [t.label for t in fit],
                        "rmse_deg": 0.0, "replay_rmse_deg": 0.0, "pendulum_rmse_deg": 0.0, "train_rmse_deg": 0.0})  # fmt: skip
    three = list(swings) + [dataclasses.replace(swings[0], label="third")]
    cv = knee_swing_models.leave_one_out(three, knee_swing_models.MODEL_CLASSES["passive"])
    labels = [s.label for s in three]
    assert [f["heldout"] for f in cv["folds"]] == labels
    for fold, train in zip(cv["folds"], seen):
        assert fold["heldout"] not in train and sorted(train) == sorted(set(labels) - {fold["heldout"]})


@pytest.mark.slow
def test_heldout_data_do_not_change_the_fold(swings):
    """Changing the held-out swing's measured knee after toe-off leaves its fold's fit as it is."""
    c = knee_swing_models.MODEL_CLASSES["passive"]
    free = ["forces.knee.k", "forces.knee.c", "forces.knee.theta0"]
    a = knee_swing_models.fit_swings([swings[0]], c, free=free, max_iter=5, progress=False)
    bent = dataclasses.replace(swings[1], knee=np.concatenate([swings[1].knee[:1], swings[1].knee[1:] + 0.2]))
    cv = knee_swing_models.leave_one_out([swings[0], bent], c, free=free, max_iter=5)
    b = knee_swing_models.fit_swings([swings[0]], c, free=free, max_iter=5, progress=False)
    np.testing.assert_array_equal(a.result.z, b.result.z)
    assert cv["folds"][1]["rmse_deg"] > 5.0  # the bent swing is scored against its bent data


@pytest.mark.slow
def test_synthetic_recovery_of_the_passive_knee(swings):
    """Knee angles made by the engine with the passive class (0.5 deg noise) on both CSU swings:
    every knee parameter the report does not flag as weakly determined comes back within 3
    standard errors. The damping ends at its bound 0 (truth 0.25 N m s/rad, 2.4 standard errors
    off) and trades against theta0 and k (r = -0.79, -0.85); the hip coupling g_hip is flagged,
    in a weak combination with c and the flexion limit."""
    c = knee_swing_models.MODEL_CLASSES["passive"]
    refs = knee_swing_models.References.of(swings)
    truth = {"forces.knee.k": 6.0, "forces.knee.c": 0.25, "forces.knee.theta0": 0.8, "forces.knee.k1": 12.0, "forces.knee.k2": 7.0,
             "forces.knee.k3": 7.16, "forces.knee.k4": 2.84, "forces.knee.g_hip": 0.45, "forces.knee.g_ankle": 1.1}  # fmt: skip
    rng = np.random.default_rng(7)
    data = []
    for s in swings:
        model = knee_swing_models.class_model(s, c, refs)
        for path, value in truth.items():
            model = ParameterSet(model, [Parameter(path)]).apply(model, jnp.asarray([value]))
        knee, status = knee_swing.simulate_knee(model, s)
        assert int(status) == jaxmbd.RESULTS.successful
        data.append(dataclasses.replace(s, knee=np.asarray(knee) + np.concatenate([[0.0], np.deg2rad(0.5) * rng.standard_normal(len(s.time) - 1)])))
    free = list(truth)
    fit = knee_swing_models.fit_swings(data, c, free=free, max_iter=60, progress=False)
    result = fit.result
    # whole names: forces.knee.k is not flagged by a combination of forces.knee.k3 and k4
    flagged = weakly_determined(result, free)
    checked = [n for n in free if n not in flagged]
    assert "forces.knee.theta0" in checked, result.identifiability
    for n in checked:
        assert abs(result.values[n] - truth[n]) <= 3.0 * result.stderr[n], (n, result.values[n], truth[n], result.stderr[n])


@pytest.mark.slow
@pytest.mark.parametrize(("side", "chosen"), [("l", "passive"), ("r", "linear")])
def test_subject01_swings_are_predicted_better_than_replay(tmp_path, monkeypatch, side, chosen):
    """`jaxmbd fit --trial opensim-subject01` (class chosen per fold from its training swing):
    every held-out swing within 1.5 deg and below the replay of the other swing. Reached: left
    passive in both folds, 0.38 / 0.35 deg; right linear in both, 1.40 / 1.47 deg (the passive
    class, which over-fits the right leg's training swing, would give 1.64 / 1.64 deg)."""
    import json

    from helpers.paths import SHARED, SHARED_ABSENT, SUBJECT01

    from jaxmbd import cli

    if not SUBJECT01.is_dir():
        pytest.skip(SHARED_ABSENT)
    monkeypatch.setenv("JAXMBD_DATA_MIRROR", str(SHARED))
    assert cli.main(["fit", "--trial", "opensim-subject01", "--side", side, "--out", str(tmp_path), "--no-progress"]) == 0
    report = json.loads((tmp_path / "fit_report.json").read_text())
    folds = report["leave_one_swing_out"]["folds"]
    assert len(folds) == 2
    assert report["model_selection"]["fold_classes"] == [chosen, chosen], report["model_selection"]
    for f in folds:
        assert f["rmse_deg"] <= 1.5 and f["rmse_deg"] < f["replay_rmse_deg"], f
