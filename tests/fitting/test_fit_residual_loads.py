"""The residual-loads fit (jaxmbd.fitting.problems.residual_loads): pelvis residuals of the 7-body gait model as a
differentiable function of segment parameters, and their fit.

Truths: whole-body Newton-Euler (the ground reaction that the motion of the bodies needs, summed
from m a and I alpha of each body, independent of the engine's multipliers), central finite
differences, a new kinematic analysis for shifted centres of mass, known parameters of a
synthetic trial, and OpenSim subject01's inverse dynamics for the real stride."""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxmbd.fitting import ParameterSet
from jaxmbd.fitting.problems import residual_loads as R

import jaxmbd
from jaxmbd.biomech import gait7_trial
from jaxmbd.biomech.gait7 import BODIES, gait7, pose, segments_winter

from helpers.paths import SUBJECT01, needs_shared

DATA = str(SUBJECT01)
W = 2 * np.pi
# Sagittal motion at 1 Hz with the left leg held (welded to the HAT): the left thigh and shank
# turn with the HAT, so their inertias act only in the sum I_hat + I_thigh_l + I_shank_l.
MOTION = dict(
    pelvis_tilt=jaxmbd.Sine(0.05, 2 * W, 0.5, 0.1), pelvis_tx=jaxmbd.Linear(0.0, 1.2), pelvis_ty=jaxmbd.Sine(0.02, 2 * W, 0.3, 0.95),
    hip_flexion_r=jaxmbd.Sine(0.4, W, 0.0, 0.1), knee_angle_r=jaxmbd.Sine(0.5, W, 1.0, -0.6), ankle_angle_r=jaxmbd.Sine(0.2, 2 * W, 2.0, 0.0),
    hip_flexion_l=0.1, knee_angle_l=-0.3, ankle_angle_l=0.05,
)  # fmt: skip
DT, NSTEPS = 0.005, 200
TRUTH = segments_winter(72.6, 0.45, 0.43, 0.25, 0.8)


def _q0(segments):
    return pose(segments, {k: (v if isinstance(v, float) else float(v(0.0)[0])) for k, v in MOTION.items()})


def newton_euler(model, q, qdd):
    """External force (ns, 2) N and moment about the global origin (ns,) N m that the motion
    needs: sum of m (a - g) and of r x m (a - g) + I alpha over the bodies."""
    m, inertia, g = np.asarray(model.mass), np.asarray(model.inertia), np.asarray(model.gravity)
    r, a, alpha = np.asarray(q)[..., :2], np.asarray(qdd)[..., :2], np.asarray(qdd)[..., 2]
    f = m[None, :, None] * (a - g)
    return f.sum(1), (r[..., 0] * f[..., 1] - r[..., 1] * f[..., 0] + inertia * alpha).sum(1)


def plate(t, force, moment):
    """A force plate on the right foot: force (ns, 2) at the centre of pressure (M / Fy, 0)."""
    cop = moment / force[:, 1]
    return {"r": {"fx": jaxmbd.PiecewiseLinear(t, force[:, 0]), "fy": jaxmbd.PiecewiseLinear(t, force[:, 1]), "px": jaxmbd.PiecewiseLinear(t, cop), "py": 0.0}}


@pytest.fixture(scope="module")
def truth():
    """The true model's motion and the ground reaction it needs (noise-free), on the analysis grid."""
    t = DT * np.arange(NSTEPS + 1)
    # a placeholder plate: the same model structure as the problems below (one compilation)
    model = gait7(TRUTH, MOTION, plate(t, np.ones((NSTEPS + 1, 2)), np.zeros(NSTEPS + 1)))
    sol = jaxmbd.kinematics(model, DT * NSTEPS, DT, q_guess=_q0(TRUTH))
    force, moment = newton_euler(model, sol.q, sol.qdd)
    return model, np.asarray(sol.t), force, moment


def test_newton_euler_ground_reaction_leaves_no_residual(truth):
    """With the ground reaction the bodies' motion needs, the pelvis residuals vanish; an extra
    10 N forward on the plate must come back as -10 N on pelvis_tx and as minus its moment about
    the pelvis origin on pelvis_tilt (OpenSim's residuals act at the pelvis origin)."""
    _, t, force, moment = truth
    problem = R.make_problem(gait7(TRUTH, MOTION, plate(t, force, moment)), 0.0, DT, NSTEPS, _q0(TRUTH))
    res = np.asarray(R.pelvis_residuals(problem, problem.model))
    assert np.max(np.abs(res)) < 1e-7
    extra = force + np.array([10.0, 0.0])
    problem = R.make_problem(gait7(TRUTH, MOTION, plate(t, extra, moment)), 0.0, DT, NSTEPS, _q0(TRUTH))
    res = np.asarray(R.pelvis_residuals(problem, problem.model))
    cop_y, origin_y = 0.0, np.asarray(MOTION["pelvis_ty"](jnp.asarray(t))[0])
    np.testing.assert_allclose(res[:, 0], -10.0, atol=1e-7)
    np.testing.assert_allclose(res[:, 1], 0.0, atol=1e-7)
    # moment of (10, 0) N at height cop_y about the origin at height origin_y: -(y_p - y_o) * 10
    np.testing.assert_allclose(res[:, 2], 10.0 * (cop_y - origin_y), atol=1e-7)


@pytest.fixture(scope="module")
def synthetic(truth):
    """The prior model of a synthetic trial: the truth with the HAT's centre of mass 30 % of its
    arm away, HAT mass +30 % and the left thigh and shank inertias -30 % / +30 %; ground
    reaction from Newton-Euler on the truth plus noise of 1 % of the peak on fx and fy."""
    model, t, force, moment = truth
    arm = float(np.linalg.norm(np.subtract(TRUTH.hat.com, TRUTH.hat.distal)))
    delta = 0.3 * arm * np.array([0.8, -0.6])  # true shift from the prior centre of mass
    prior = dataclasses.replace(TRUTH, hat=dataclasses.replace(TRUTH.hat, com=tuple(np.asarray(TRUTH.hat.com) - delta)))
    noisy = force + 0.01 * np.abs(force).max(0) * np.random.default_rng(5).standard_normal(force.shape)
    base = gait7(prior, MOTION, plate(t, noisy, moment))
    factors = {"hat": 1.3, "thigh_l": 0.7, "shank_l": 1.3}
    mass = np.asarray(base.mass).copy()
    inertia = np.asarray(base.inertia).copy()
    mass[0] *= factors["hat"]
    for body in ("thigh_l", "shank_l"):
        inertia[BODIES.index(body)] *= factors[body]
    base = base.replace(mass=jnp.asarray(mass), inertia=jnp.asarray(inertia))
    problem = R.make_problem(base, 0.0, DT, NSTEPS, _q0(prior), total_mass=72.6, arms=R.segment_arms(prior))
    true = {"hat.mass": float(model.mass[0]), "hat.com_x": delta[0], "hat.com_y": delta[1]}
    for body in ("thigh_l", "shank_l"):
        true[f"{body}.inertia"] = float(model.inertia[BODIES.index(body)])
    return problem, true


def test_com_shift_in_closed_form_matches_a_new_kinematic_analysis(synthetic):
    """Moving centres of mass and changing masses: inverse dynamics along the shifted body
    coordinates equals a new position, velocity and acceleration analysis of the changed model."""
    problem, _ = synthetic
    free = ("hat.mass", "hat.com_x", "hat.com_y", "thigh_r.com_x", "shank_r.com_y", "foot_r.com_x", "foot_r.inertia")
    params = ParameterSet(problem.model, R.segment_parameters(problem, free, priors=False))
    z = params.z0 + jnp.asarray([0.1, 0.5, -0.4, 0.3, -0.6, 0.8, 0.2])
    fast = np.asarray(R.residual_model(problem, params, "inverse")(z))
    slow = np.asarray(R.residual_model(problem, params, "kinematics")(z))
    assert np.max(np.abs(fast - np.asarray(R.pelvis_residuals(problem, problem.model)))) > 1.0  # the change matters
    np.testing.assert_allclose(fast, slow, atol=1e-7)


@pytest.mark.slow
def test_gradients_match_central_differences(synthetic):
    """d residuals / dz of both methods (inverse dynamics; kinematics through the implicit
    function theorem) against central differences, h = 1e-5."""
    problem, _ = synthetic
    free = ("hat.mass", "hat.com_x", "shank_r.com_y", "thigh_r.inertia")
    params = ParameterSet(problem.model, R.segment_parameters(problem, free))
    scales = R.residual_scales(problem)
    z = params.z0 + jnp.asarray([0.05, 0.3, -0.2, 0.1])
    h = 1e-5
    for method in ("inverse", "kinematics"):
        fn = R.data_residuals(problem, params, scales, method)  # not jitted: reuses the compiled analyses
        jac = np.asarray(jax.jacfwd(fn)(z))
        fd = np.stack([(np.asarray(fn(z + h * e)) - np.asarray(fn(z - h * e))) / (2 * h) for e in jnp.eye(len(free))], axis=1)
        assert np.max(np.abs(fd)) > 1e-2
        np.testing.assert_allclose(jac, fd, atol=1e-6 * np.max(np.abs(fd)), err_msg=method)


@pytest.mark.slow  # a synthetic-recovery study (9 s); the residual's gradients and closed form stay in the default set
def test_synthetic_recovery_and_identifiability(synthetic):
    """Start 30 % away (priors there too, weight 1e-4, only to hold what the data cannot see);
    the HAT mass comes back within 1 %, its centre of mass within 1 % of its arm; the left thigh
    and shank inertias, which turn with the HAT, are flagged as a combination the data cannot
    separate, and nothing else is. Slow; the default set keeps the residual's gradients and its
    closed-form centre-of-mass shift."""
    problem, true = synthetic
    free = ("hat.mass", "hat.com_x", "hat.com_y", "thigh_l.inertia", "shank_l.inertia")
    result, report = R.fit_problem(problem, free, prior_weight=1e-4, mass_sd=0.3, inertia_sd=0.3, com_sd=0.3, progress=False)
    assert result.status == "converged", result.message
    arm = problem.arms["hat"]
    assert abs(result.values["hat.mass"] / true["hat.mass"] - 1) < 0.01
    for c in ("hat.com_x", "hat.com_y"):
        assert abs(result.values[c] - true[c]) < 0.01 * arm, (c, result.values[c], true[c])
    weak = [w for w in result.identifiability if w.startswith("weakly determined")]
    assert weak and all("thigh_l.inertia" in w or "shank_l.inertia" in w for w in weak), result.identifiability
    assert any("thigh_l.inertia" in w and "shank_l.inertia" in w for w in result.identifiability), result.identifiability
    assert not any("hat." in w for w in result.identifiability), result.identifiability
    assert report["total_mass_kg"]["fitted"] == pytest.approx(72.6, abs=1e-3)
    assert report["residuals"]["pelvis_tilt_moment"]["rms_change_percent"] < -50.0


@pytest.mark.slow
@needs_shared
def test_real_stride_fit(tmp_path):
    """Subject01's right stride: at the priors the residuals are those of
    `gait7_trial.inverse_dynamics_trial` (checked against OpenSim in test_gait7); the fit holds the
    weighed 72.6 kg, lowers the pelvis_tilt RMS by 25 % or more (reached: 31 %) without raising
    the force residuals, and moves no segment mass or inertia by more than 10 %."""
    files = [os.path.join(DATA, f) for f in ("subject01_walk_IK.mot", "subject01_walk_grf.mot", "subject01.osim")]
    _, report = R.fit_residuals(*files, out=str(tmp_path), progress=False)
    trial = gait7_trial.inverse_dynamics_trial(*files)
    before = report["residuals"]
    for col in R.COLUMNS:
        rms = float(np.sqrt(np.mean(np.asarray(trial.moments[col]) ** 2)))
        assert before[col]["before_rms"] == pytest.approx(rms, rel=1e-6)
    assert report["total_mass_kg"]["fitted"] == pytest.approx(72.6, abs=0.01)
    assert before["pelvis_tilt_moment"]["rms_change_percent"] <= -25.0
    assert before["pelvis_tx_force"]["rms_change_percent"] <= 0.0 and before["pelvis_ty_force"]["rms_change_percent"] <= 0.0
    for body, seg in report["segments"].items():
        assert abs(seg["mass_change_percent"]) < 10 and abs(seg["inertia_change_percent"]) < 10, (body, seg)
    assert (tmp_path / "residual_report.json").is_file() and (tmp_path / "fit_result.json").is_file()
