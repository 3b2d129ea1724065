"""Ground reactions from whole-body momentum on OpenSim's subject01 walk: the predictor with its
one fitted parameter (`problems.momentum_grf`), trained on the right stance and judged on the
left foot's, whose force data it never sees; and the joint fit with that stance
(`problems.joint_momentum`, `jaxmbd fit --problem joint --stance momentum`): the mass
bookkeeping against a model whose masses are changed, and the fit on subject01's strides."""

import dataclasses
import json

import jax.numpy as jnp
import numpy as np
import pytest
from helpers.paths import SUBJECT01

from jaxmbd import cli
from jaxmbd.biomech import whole_body
from jaxmbd.biomech.legs import legs
from jaxmbd.biomech.opensim_kinematics import ModelKinematics
from jaxmbd.biomech.sagittal import SagittalModel
from jaxmbd.datasets import read_osim
from jaxmbd.fitting.problems import foot_contact, joint_gait, joint_momentum, knee_swing, knee_swing_models, momentum_grf
from jaxmbd.fitting.problems.foot_contact_data import coordinate_splines

from helpers.interrupt import run_interrupted

IK, GRF, OSIM = (SUBJECT01 / "subject01_walk_IK.mot", SUBJECT01 / "subject01_walk_grf.mot", SUBJECT01 / "subject01.osim")


@pytest.fixture(scope="module")
def stances():
    if not SUBJECT01.is_dir():
        pytest.skip("the shared subject01 walk is absent")
    return foot_contact.load_trial(SUBJECT01)


def test_held_out_foot_of_subject01(stances):
    """Held-out vertical r 0.997 / 3.0 % BW, AP r 0.913 / 4.0 % BW, CoP 2.0 cm (train 3.6 cm),
    delay 26 ms when written (the contact fit: 0.915 / 17.7, 0.77 / 7.7, 7.7 cm); the issue's
    anchors are r >= 0.97, <= 8 % BW, r >= 0.85, <= 5 % BW and 3 cm."""
    fit = momentum_grf.fit_momentum(momentum_grf.MomentumTrial.load(IK, OSIM), stances["r"][0], stances["l"][0])
    assert 0.01 < fit.strike_delay < 0.045
    held = fit.report["heldout"]
    assert held["vertical"]["r"] > 0.99 and held["vertical"]["rms_bw_pct"] < 4.0
    assert held["ap"]["r"] > 0.88 and held["ap"]["rms_bw_pct"] < 4.5
    assert held["cop_rms_m"] < 0.03 and fit.report["train"]["cop_rms_m"] < 0.045
    entry = momentum_grf.report_entry(fit)
    assert entry["heldout_grf_vertical_r"] == held["vertical"]["r"] and entry["strike_delay_s"] == fit.strike_delay


def test_scaled_masses_equal_the_momentum_of_a_model_with_those_masses(stances):
    """`MomentumStance.forces` with shank and foot masses changed by +12 % and -7 % equals the
    share times the momentum balance of the .osim model with those bodies' masses changed and
    the difference taken from the pelvis (the total held), computed afresh."""
    train = stances["r"][0]
    sag = SagittalModel(read_osim(OSIM))
    leg = legs(sag)["r"]
    trial = momentum_grf.MomentumTrial.load(IK, OSIM)
    events = momentum_grf.fit_momentum(trial, train, stances["l"][0]).events
    terms = joint_momentum.momentum_stances(trial, {"train": train}, events, leg.shank.mass, leg.foot.mass)["train"]
    ours = np.asarray(terms.forces(1.12 * leg.shank.mass, 0.93 * leg.foot.mass))

    model = read_osim(OSIM)
    members = lambda planar: sag.bodies[sag.names.index(planar)].members
    bodies = dict(model.bodies)
    moved = 0.0
    for side_leg in legs(sag).values():
        for names, factor in (([*members(side_leg.chain[1])], 1.12), ([b for p in side_leg.chain[2:] for b in members(p)], 0.93)):
            for b in names:
                moved += (factor - 1) * bodies[b].mass
                bodies[b] = dataclasses.replace(bodies[b], mass=factor * bodies[b].mass)
    bodies["pelvis"] = dataclasses.replace(bodies["pelvis"], mass=bodies["pelvis"].mass - moved)
    changed = dataclasses.replace(model, bodies=bodies)
    kin = ModelKinematics(changed)
    spline = coordinate_splines(SagittalModel(changed), IK, cutoff=whole_body.CUTOFF)
    total = whole_body.momentum_ground_reaction(kin, spline, train.time)
    split = whole_body.support_split(train.time, events)["r"]
    expected = split.apply(total, whole_body.momentum_ground_reaction(kin, spline, split.strike))[:, :2]
    np.testing.assert_allclose(ours, expected, rtol=0, atol=1e-9 * train.body_weight)
    assert np.abs(ours - np.asarray(terms.forces(leg.shank.mass, leg.foot.mass))).max() > 1.0  # the masses act (N)


@pytest.mark.slow  # one joint fit, about a minute
def test_cli_joint_momentum_fit_of_subject01(tmp_path):
    """One parameter vector: held-out stride knee RMSE 1.00 deg, held-out vertical GRF r 0.997 /
    3.0 % BW, CoP 2.0 cm when written; the report says how the signals are coupled. The shank
    mass's standard error, with the knee and GRF rows each at their own residual variance, was
    0.22 kg (3.50 kg fitted)."""
    out = tmp_path / "joint"
    files = ["--ik", str(IK), "--grf", str(GRF), "--model", str(OSIM)]
    assert cli.main(["fit", "--problem", "joint", *files, "--stance", "momentum", "--out", str(out), "--no-progress"]) == 0
    report = json.loads((out / "fit_report.json").read_text())
    assert report["heldout_knee_rmse_deg"] < 2.0 and report["heldout_knee_rmse_deg"] < report["swing"]["replay_heldout_rmse_deg"]
    assert report["heldout_grf_vertical_r"] > 0.99 and report["heldout_grf_vertical_rms_pct_bw"] < 4.0
    assert report["heldout_cop_rms_m"] < 0.03 and "centre_of_pressure" in report
    assert "shank and foot masses enter both signals" in report["coupling"]
    stderr = {p["name"]: p["stderr"] for p in report["fit"]["parameters"]}
    assert 0.1 < stderr["bodies.shank.mass"] < 0.4 and (out / "joint_fit.png").is_file()


@pytest.mark.slow  # three runs of a short joint fit, about two minutes
def test_cli_joint_momentum_fit_resumes_after_an_interrupt(tmp_path, monkeypatch):
    """A momentum joint fit interrupted (Ctrl-C) after its second checkpoint write resumes to the
    report of the uninterrupted fit: the same parameters, standard errors and held-out figures."""
    files = ["--ik", str(IK), "--grf", str(GRF), "--model", str(OSIM)]
    argv = ["fit", "--problem", "joint", *files, "--stance", "momentum", "--max-iter", "3", "--no-progress", "--out"]
    assert cli.main([*argv, str(tmp_path / "full")]) == 0
    assert run_interrupted([*argv, str(tmp_path / "cut")], monkeypatch, after_writes=2) == 130
    assert not (tmp_path / "cut" / "fit_report.json").exists() and list((tmp_path / "cut").rglob("checkpoint.json"))
    assert cli.main(["fit", "--resume", str(tmp_path / "cut"), "--no-progress"]) == 0
    full, resumed = (json.loads((tmp_path / t / "fit_report.json").read_text()) for t in ("full", "cut"))
    assert resumed["fit"] == full["fit"] and resumed["coupling"] == full["coupling"]
    keys = [k for k in full if k.startswith(("heldout_", "train_")) or k == "strike_delay_s"]
    assert len(keys) >= 13 and [resumed[k] for k in keys] == [full[k] for k in keys]


@pytest.mark.slow  # one joint fit, about a minute
def test_synthetic_recovery_of_the_momentum_joint_fit(stances):
    """subject01's right stride with its knee angles made by the engine (linear class, shank mass
    +10 % and foot mass -10 % of their priors) and its stance's ground reaction from the momentum
    balance with those masses and the real stance's heel-strike delay, 0.5 deg and 2 % BW noise.
    The delay comes back within 2 ms, and every parameter, those the report names in weakly
    determined combinations included, is within 3 standard errors of its truth (the knee rows
    and the GRF rows each with their own residual variance). Measured: shank 3.61 +- 0.51 kg for
    3.94 and foot 1.51 +- 0.22 kg for 1.36, 0.64 and 0.65 standard errors off; no parameter more
    than 0.73 off. With one pooled variance the errors were four times smaller and the masses 2.6
    off: the GRF rows, small in their units, diluted it (docs/fitting.md).
    (`test_scaled_masses_equal_the_momentum_of_a_model_with_those_masses` checks the momentum
    balance itself.)"""
    strides = joint_gait.opensim_strides(IK, GRF, OSIM)
    train, heldout = strides["r"][0], strides["l"][0]
    linear = knee_swing_models.MODEL_CLASSES["linear"]
    swings, _, params, prog, args, knee_rows = joint_gait.swing_block(train.swing, heldout.swing, linear, None)
    truth = np.array(knee_swing.grid_start(params, lambda z: prog.residuals(z, *args)))
    for name, factor in (("bodies.shank.mass", 1.1), ("bodies.foot.mass", 0.9)):
        truth[params.names.index(name)] += np.log(factor)  # log-transformed
    rng = np.random.default_rng(3)
    knee, status = knee_swing.simulate_knee(params.apply(None, jnp.asarray(truth)), swings[0])
    assert int(status) == 0
    exact = dataclasses.replace(train.swing, knee=np.asarray(knee)[: len(train.swing.time)])
    _, _, _, prog_exact, args_exact, _ = joint_gait.swing_block(exact, heldout.swing, linear, None)
    assert np.abs(np.asarray(prog_exact.residuals(jnp.asarray(truth), *args_exact))[:knee_rows]).max() < 1e-9  # data = the fit's model
    noise = np.concatenate([[0.0], np.deg2rad(0.5) * rng.standard_normal(len(exact.time) - 1)])
    swing = dataclasses.replace(exact, knee=exact.knee + noise)

    trial = momentum_grf.MomentumTrial.load(IK, OSIM)
    real = momentum_grf.fit_momentum(trial, train.stance, heldout.stance)
    terms = joint_momentum.momentum_stances(trial, {"train": train.stance}, real.events, train.swing.shank.mass, train.swing.foot.mass)["train"]
    values = {name: float(v) for name, v in params.values(jnp.asarray(truth)).items()}
    f = np.asarray(terms.forces(values["bodies.shank.mass"], values["bodies.foot.mass"]))
    bw, n = train.stance.body_weight, len(train.stance.time)
    stance = dataclasses.replace(train.stance, fy=f[:, 1] + 0.02 * bw * rng.standard_normal(n), fx=f[:, 0] + 0.02 * bw * rng.standard_normal(n))

    fit = joint_momentum.fit_joint_momentum(joint_gait.Stride(stance, swing), heldout, IK, OSIM, model_class=linear, progress=False)
    result = fit.result
    assert abs(fit.report["strike_delay_s"] - real.strike_delay) <= 0.002
    for name in params.names:
        off = abs(result.values[name] - values[name]) / result.stderr[name]
        assert off <= 3.0, (name, result.values[name], values[name], result.stderr[name])


def test_cli_refuses_the_momentum_stance_without_whole_body_motion(tmp_path, capsys):
    assert cli.main(["fit", "--problem", "joint", "--stance", "momentum", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "--stance momentum needs the motion of every body" in capsys.readouterr().err
    assert cli.main(["fit", "--problem", "contact", "--stance", "momentum", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "--stance applies to the joint problem" in capsys.readouterr().err
