"""GRF from foot contact spheres (jaxmbd.fitting.problems.foot_contact): the prediction against hand
formulas on made-up foot states, the approach velocity on a ramp, the prescribed foot motion
against the engine's kinematics of the 7-body model, recovery of known contact parameters from
GRF they generate on the real foot motion, and the held-out fit on OpenSim's subject01 walk."""

import dataclasses
import math
import os

import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd.fitting import Parameter, ParameterSet
from jaxmbd.fitting.params import to_unconstrained
from jaxmbd.fitting.problems import foot_contact

from helpers import load_script, weakly_determined
from helpers.paths import SUBJECT01, needs_shared

DATA = str(SUBJECT01)
needs_data = needs_shared


def _still_stance(n, y, vx=0.0, phi=0.0):
    """A made-up stance: the foot's centre of mass at height y m, angle phi, sliding at vx m/s."""
    t = np.linspace(0.0, 0.1, n)
    q = np.column_stack([vx * t, np.full(n, y), np.full(n, phi)])
    qd = np.column_stack([np.full(n, vx), np.zeros(n), np.zeros(n)])
    z = np.zeros(n)
    return foot_contact.Stance("r", t, z, z, z, q, qd, 0.25, 0.0, 0.1, 700.0, foot_contact.Segment(1.0, 0.01, (0.0, 0.0), (0.2, 0.0)))


def test_prediction_matches_hand_formulas():
    """Two spheres under a level foot sliding at 0.2 m/s on a belt running at 0.25 m/s: N = K d^n
    each, friction -mu N tanh(v/vs), centre of pressure the N-weighted x of the spheres in the lab."""
    stance = _still_stance(5, 0.1, vx=0.2)
    model, _ = foot_contact.foot_model(stance, {"a": (-0.1, 0.0), "b": (0.1, 0.0)}, law="hunt-crossley", friction="tanh",
                                       start={"depth": 0.0})  # fmt: skip
    k, n, g, mu, vs = (foot_contact.START[key] for key in ("stiffness", "exponent", "ground_height", "mu", "smoothing"))
    # centre heights 0.1 + y for depths g + r - (0.1 + y) of 4 mm and 1 mm (no rate: damping idle)
    heights = {"a": g + foot_contact.RADIUS - 0.004 - 0.1, "b": g + foot_contact.RADIUS - 0.001 - 0.1}
    params = ParameterSet(model, [Parameter(f"forces.{c}.point[1]") for c in heights])
    model = params.apply(None, jnp.asarray(list(heights.values())))
    p = foot_contact.predict(model, stance)
    normal = k * np.array([0.004, 0.001]) ** n
    np.testing.assert_allclose(p["normal"], np.tile(normal, (5, 1)), rtol=1e-12)
    np.testing.assert_allclose(p["fx"], -mu * normal.sum() * math.tanh(0.2 / vs), rtol=1e-12)
    lab = stance.q[:, 0] + 0.25 * stance.time
    np.testing.assert_allclose(p["cop"], lab + (-0.1 * normal[0] + 0.1 * normal[1]) / normal.sum(), atol=1e-12)


def test_bristle_prediction_matches_the_closed_form():
    """The same foot sliding at 0.2 m/s from touch-down on bristle contacts: each sphere's
    deflection is z_max (1 - exp(-v t / z_max)), z_max = mu N / k_t (Dahl at constant v and N),
    its force -k_t z; the tanh law's smoothing is no parameter of the bristle fit."""
    stance = _still_stance(41, 0.1, vx=0.2)
    model, touch = foot_contact.foot_model(stance, {"a": (-0.1, 0.0), "b": (0.1, 0.0)}, law="hunt-crossley", friction="bristle",
                                           start={"depth": 0.0, "tangential_stiffness": 3e4})  # fmt: skip
    k, n, g, mu = (foot_contact.START[key] for key in ("stiffness", "exponent", "ground_height", "mu"))
    heights = {"a": g + foot_contact.RADIUS - 0.004 - 0.1, "b": g + foot_contact.RADIUS - 0.001 - 0.1}
    model = ParameterSet(model, [Parameter(f"forces.{c}.point[1]") for c in heights]).apply(None, jnp.asarray(list(heights.values())))
    p = foot_contact.predict(model, stance)
    z_max = mu * k * np.array([0.004, 0.001]) ** n / 3e4
    z = z_max * (1.0 - np.exp(-0.2 * stance.time[:, None] / z_max))
    np.testing.assert_allclose(p["fx"], -3e4 * z.sum(axis=1), rtol=1e-10, atol=1e-12)
    assert float(p["fx"][-1]) == pytest.approx(-mu * float(np.sum(p["normal"][-1])), rel=1e-3)  # slid: saturated
    labels = [q.label for q in foot_contact.default_parameters(model, touch)]
    assert "contact.tangential_stiffness" in labels and "contact.smoothing" not in labels


def test_fitted_foot_model_file_round_trip(tmp_path):
    """The foot model with its contacts written to and read from the model file predicts the same."""
    stance = _still_stance(4, 0.1, vx=0.2)
    model, _ = foot_contact.foot_model(stance, {"a": (-0.1, 0.0), "b": (0.1, 0.0)}, start={"depth": 0.004})
    path = tmp_path / "contact-fit.toml"
    path.write_text(jaxmbd.dump_model(model))
    again, first = foot_contact.predict(jaxmbd.load_model(path), stance), foot_contact.predict(model, stance)
    assert float(np.min(first["fy"])) > 0
    for key in ("fy", "fx", "cop"):
        np.testing.assert_allclose(again[key], first[key], rtol=1e-12)


def test_approach_velocity_on_a_ramp():
    """depth = a (t - t*) crosses zero between samples: the rate there is a (and a quadratic's
    rate at its root, 2 c t*, to the interpolation error)."""
    t = np.linspace(0.0, 1.0, 101)
    assert float(foot_contact.approach_velocity(jnp.asarray(0.7 * (t - 0.333)), jnp.full(101, 0.7))) == pytest.approx(0.7, rel=1e-12)
    depth, rate = 2.0 * (t**2 - 0.5**2), 4.0 * t
    assert float(foot_contact.approach_velocity(jnp.asarray(depth - 1e-3), jnp.asarray(rate))) == pytest.approx(2.0, abs=0.03)
    assert float(foot_contact.approach_velocity(jnp.asarray(-1.0 - t), jnp.asarray(rate))) == 0.0


@pytest.fixture(scope="module")
def trial():
    return foot_contact.load_trial(DATA)


@needs_data
def test_trial_has_one_complete_stance_per_foot(trial):
    (right,), (left,) = trial["r"], trial["l"]
    assert (right.heel_strike, right.toe_off) == pytest.approx((0.618, 1.410), abs=2e-3)
    assert (left.heel_strike, left.toe_off) == pytest.approx((1.247, 2.018), abs=2e-3)
    # the belt runs backward at about the walking speed (README: about 1.1 m/s)
    assert -1.2 < right.belt_velocity < -1.0 and abs(right.belt_velocity - left.belt_velocity) < 0.02


@needs_data
def test_delayed_stances_read_the_kinematics_later(trial):
    """The foot's motion of a stance read 10 ms later is that of the same stance two samples
    (200 Hz) on: y, angle and their rates, both feet; the forces and events stay as they are."""
    later = foot_contact.load_trial(DATA, delay=0.01)
    for side in "rl":
        (now,), (late,) = trial[side], later[side]
        assert (late.heel_strike, late.toe_off, late.delay) == (now.heel_strike, now.toe_off, 0.01)
        np.testing.assert_array_equal(late.fy, now.fy)
        np.testing.assert_allclose(late.q[:-2, 1:], now.q[2:, 1:], rtol=0, atol=1e-9)
        np.testing.assert_allclose(late.qd[:-2, 1:], now.qd[2:, 1:], rtol=0, atol=1e-6)


def test_delayed_csu_stances_read_the_markers_later():
    """The same for the Cleveland State trial, one marker sample later; no stance is complete
    when the delay moves every window out of the markers."""
    now = foot_contact.csu_stances()
    step = float(np.median(np.diff(now[0].time)))
    later = foot_contact.csu_stances(delay=step)
    assert [s.heel_strike for s in later] == [s.heel_strike for s in now]
    for a, b in zip(now, later):
        np.testing.assert_array_equal(b.fx, a.fx)
        np.testing.assert_allclose(b.q[:-1, 1:], a.q[1:, 1:], rtol=0, atol=1e-9)
        np.testing.assert_allclose(b.qd[:-1, 1:], a.qd[1:, 1:], rtol=0, atol=1e-9)
    assert foot_contact.csu_stances(delay=1e3) == [] and foot_contact.csu_stances(delay=-1e3) == []


def test_fits_at_other_delays_and_starts_share_one_program():
    """The residual program compiled for one CSU fit (delay 0, first start) is the one of the
    fit at another delay and start, and gives that fit's own residuals: GRF errors of its
    stance on its model, priors about its layout."""
    step = float(np.median(np.diff(foot_contact.csu_stances()[1].time)))
    sets = []
    for delay, start in ((0.0, foot_contact.STARTS[0]), (2 * step, foot_contact.STARTS[1])):
        train = foot_contact.csu_stances(delay=delay)[1]
        model, touch = foot_contact.foot_model(train, start=start)
        sets.append((train, ParameterSet(model, foot_contact.default_parameters(model, touch))))
    (_, first), (train, other) = sets
    program = foot_contact._fit_residuals(first)
    assert foot_contact._fit_residuals(other) is program
    z = other.z0 + 0.1 * jnp.sin(jnp.arange(len(other)))
    own = jnp.concatenate([foot_contact.grf_residuals(other.apply(None, z), train, 0.5), other.prior_residuals(z)])
    shared = program(z, other.constants(), foot_contact._fit_data(train, 0.5))
    np.testing.assert_allclose(shared, own, rtol=1e-12, atol=1e-14)
    assert not np.allclose(program(z, first.constants(), foot_contact._fit_data(train, 0.5)), own)


def _synthetic(stance, law, friction, friction_parameter, noise_bw=0.0, seed=0):
    """GRF made by known contacts (`law`, `friction`) on the measured `stance`, with `noise_bw` x
    body weight of Gaussian noise on both components: (synthetic stance, free names, truth).
    Free and known: the spheres' heights and stiffnesses, exponent, damping, mu and the friction
    law's own `friction_parameter` (name, value)."""
    model, touch = foot_contact.foot_model(stance, law=law, friction=friction)
    name, value = friction_parameter
    free = [f"{c}.{k}" for c in foot_contact.SPHERES for k in ("y", "stiffness")] + ["contact.exponent", "contact.damping", "contact.mu", name]
    params = ParameterSet(model, foot_contact.default_parameters(model, touch, free))
    truth = {"heel.y": touch["heel"] - 0.006, "heel.stiffness": 4e5, "forefoot.y": touch["forefoot"] - 0.012, "forefoot.stiffness": 1.5e5,
             "toe.y": touch["toe"] - 0.004, "toe.stiffness": 3e5, "contact.exponent": 1.4, "contact.damping": 0.6, "contact.mu": 0.7,
             name: value}  # fmt: skip
    z = [to_unconstrained(p.transform, truth[p.label], p.label) for p in params.parameters]
    generated = foot_contact.predict(params.apply(None, jnp.asarray(z)), stance)
    rng, noise = np.random.default_rng(seed), noise_bw * stance.body_weight
    fy, fx = np.asarray(generated["fy"]), np.asarray(generated["fx"])
    if noise:
        fy, fx = fy + noise * rng.standard_normal(len(stance.time)), fx + noise * rng.standard_normal(len(stance.time))
    return dataclasses.replace(stance, fy=fy, fx=fx), free, truth


@pytest.mark.slow  # a long study (tens of seconds): run by scripts/slow-tests
@needs_data
def test_synthetic_parameters_recovered(trial):
    """GRF generated by known contacts on the real right-foot motion; the fit from the default
    start (other stiffnesses, depths, damping, friction) recovers them."""
    synthetic, free, truth = _synthetic(trial["r"][0], "hunt-crossley", "tanh", ("contact.smoothing", 0.02))
    fit = foot_contact.fit_grf(synthetic, synthetic, law="hunt-crossley", friction="tanh", start={}, free=free, max_iter=200, levelled=False)
    for name, value in truth.items():
        tol = 1e-6 if name.endswith(".y") else 1e-3 * abs(value)  # m; relative
        assert fit.result.values[name] == pytest.approx(value, abs=tol), name
    assert fit.report["train"]["vertical"]["rms_bw_pct"] < 1e-3


@pytest.mark.slow  # one contact fit of the real stance (about 10 s after compiling)
@needs_data
def test_synthetic_bristle_parameters_recovered_within_three_standard_errors(trial):
    """GRF made by the default contact model (Flores normal force, Dahl bristle friction) on the
    real right-foot motion, with 2 % body weight of noise on both components: the fit from the
    default start recovers every parameter the report does not flag as weakly determined within 3
    standard errors (seed 11; seeds 1-3 gave at most 2.5 standard errors, the bristle stiffness),
    and leaves residuals of the noise's size. The three sphere stiffnesses are flagged, a weak
    combination, each correlated with the exponent at r > 0.97: the stance determines the force
    each sphere carries better than its split between stiffness and exponent."""
    synthetic, free, truth = _synthetic(trial["r"][0], "flores", "bristle", ("contact.tangential_stiffness", 5e3), noise_bw=0.02, seed=11)
    fit = foot_contact.fit_grf(synthetic, synthetic, start={}, free=free, max_iter=200, levelled=False)
    result = fit.result
    assert result.status == "converged", result.message
    flagged = weakly_determined(result, free)
    checked = [n for n in free if n not in flagged]
    assert {"heel.y", "forefoot.y", "toe.y", "contact.mu", "contact.tangential_stiffness"} <= set(checked), result.identifiability
    for n in checked:
        assert abs(result.values[n] - truth[n]) <= 3.0 * result.stderr[n], (n, result.values[n], truth[n], result.stderr[n])
    for component in ("vertical", "ap"):
        assert fit.report["train"][component]["rms_bw_pct"] == pytest.approx(2.0, abs=0.4), component


@pytest.mark.slow  # seven fits of the scan (about a minute)
@needs_data
def test_synthetic_kinematic_delay_recovered():
    """GRF made by known contacts (the default law) on the right foot's motion read 30 ms later,
    2 % BW of noise: the scan (0 to 60 ms by 20 ms, then halfway to the best one's neighbours)
    fits 30 ms, the contacts' residuals are the noise's, and 0 ms costs more."""
    truth_delay = 0.03
    synthetic, free, _ = _synthetic(foot_contact.load_trial(DATA, delay=truth_delay)["r"][0], foot_contact.LAW, foot_contact.FRICTION,
                                    ("contact.tangential_stiffness", 5e3), noise_bw=0.02, seed=5)  # fmt: skip

    def stances(delay):
        right = dataclasses.replace(foot_contact.load_trial(DATA, delay=delay)["r"][0], fy=synthetic.fy, fx=synthetic.fx)
        return right, right

    delayed = foot_contact.fit_grf_delays(stances, delays=(0.0, 0.02, 0.04, 0.06), start={}, free=free, max_iter=200, levelled=False)
    assert delayed.delay == truth_delay
    costs = {e["delay_s"]: e["training_cost"] for e in delayed.scan}
    assert set(costs) >= {0.0, 0.02, 0.03, 0.04, 0.06} and costs[0.0] > 2 * costs[truth_delay]
    for component in ("vertical", "ap"):
        assert delayed.fit.report["train"][component]["rms_bw_pct"] == pytest.approx(2.0, abs=0.4), component


@pytest.fixture(scope="module")
def fit(trial):
    """The fit on the right stance, predicting the left one."""
    return foot_contact.fit_grf(trial["r"][0], trial["l"][0])


@needs_data
@pytest.mark.slow
def test_heldout_stance_fit(fit):
    """Measured numbers in docs/contact-fitting.md (Flores, bristle friction, IK at 12 Hz, two
    starts): train r 0.975, 8.0 % BW, AP r 0.79; held-out r 0.915, 17.7 % BW, AP r 0.77 (the
    goal r >= 0.95, <= 10 % BW is not reached; tanh friction gave AP r 0.22 and 0.60)."""
    train, held = fit.report["train"], fit.report["heldout"]
    assert train["vertical"]["r"] > 0.97 and train["vertical"]["rms_bw_pct"] < 8.5
    assert held["vertical"]["r"] > 0.905 and held["vertical"]["rms_bw_pct"] < 18.5
    assert train["ap"]["r"] > 0.75 and held["ap"]["r"] > 0.7
    assert held["ap"]["rms_bw_pct"] < 10.0 and held["cop_rms_m"] < 0.09


@needs_data
@pytest.mark.slow
def test_prescribed_foot_matches_engine_kinematics():
    """The foot of the OpenSim loader (the model's own kinematics, legs found by topology, the
    moving knee) against jaxmbd.kinematics of the driven 7-body model of
    `jaxmbd.biomech.gait7_trial` (constraint solve), foot_r pose and velocity."""
    from jaxmbd import kinematics
    from jaxmbd.biomech import gait7_trial
    from jaxmbd.biomech import SagittalModel
    from jaxmbd.biomech.legs import legs
    from jaxmbd.datasets import read_osim
    from jaxmbd.biomech.gait7 import COORDINATES, pose
    from jaxmbd.fitting.problems import foot_contact_data

    paths = [os.path.join(DATA, f) for f in ("subject01_walk_IK.mot", "subject01_walk_grf.mot", "subject01.osim")]
    model, knots, coords, segments, _ = gait7_trial.trial_model(*paths, window=(0.9, 1.0), moving_knee=True)
    k0 = int(np.argmin(np.abs(knots - 0.9)))
    sol = kinematics(model, knots[k0] + 0.05, 1 / 60, t0=knots[k0], q_guess=pose(segments, dict(zip(COORDINATES, coords[k0]))))
    sag = SagittalModel(read_osim(paths[2]))
    leg = legs(sag)["r"]
    np.testing.assert_allclose(leg.foot.com, segments.foot.com, atol=1e-12)
    spline = foot_contact_data.coordinate_splines(sag, paths[0], cutoff=6.0)
    q, qd = foot_contact_data.foot_state(sag, leg, spline, np.asarray(sol.t))
    i = model.body_names.index("foot_r")
    np.testing.assert_allclose(np.asarray(sol.q)[:, i], q, atol=1e-12)
    np.testing.assert_allclose(np.asarray(sol.qd)[:, i], qd, atol=1e-5)


def _example(name):
    return load_script(f"examples/{name}.py", name)


@needs_data
@pytest.mark.slow
def test_stance_simulation_on_fitted_contacts(fit):
    """Forward stance of the 7-body model on the fitted spheres: it finishes, stays physical, and
    the whole body's momentum changes by the impulse of gravity and the ground reaction of both
    feet (Newton's second law for the system; joints and drivers are internal, the tilt driver a
    pure torque)."""
    from jaxmbd._contact import ground_reaction

    ex = _example("simulate_stance_contact")
    sol, model, curves = ex.simulate_stance(DATA, fit.train, foot_contact.contacts(fit.model))
    numbers = ex.summary(sol, curves, fit.train.body_weight)
    # it finishes: no failure (a warning status such as energy_drift flags accuracy, which the
    # momentum balance below checks directly)
    assert not jaxmbd.RESULTS.is_failure(numbers["status"]) and numbers["finite"]
    assert 0.5 < numbers["peak_vertical_bw"] < 3.0 and np.min(curves["fy"]) >= 0.0
    assert numbers["pelvis_height_max_drift_m"] < 0.10 and numbers["vertical"]["r"] > 0.8
    force = np.asarray(ground_reaction(model, sol)[0])
    t, mass = np.asarray(sol.t), np.asarray(model.mass)
    momentum = np.einsum("b,tbk->tk", mass, np.asarray(sol.qd)[:, :, :2])
    impulse = np.trapezoid(force - np.array([0.0, mass.sum() * foot_contact.G]), t, axis=0)
    np.testing.assert_allclose(momentum[-1] - momentum[0], impulse, atol=0.5)  # N s, of ~600 N s
