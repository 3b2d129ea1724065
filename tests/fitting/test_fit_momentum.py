"""Ground reactions from whole-body momentum on OpenSim's subject01 walk: the predictor with its
one fitted parameter (`problems.momentum_grf`), trained on the right stance and judged on the
left foot's, whose force data it never sees; and the joint fit with that stance
(`problems.joint_momentum`, `jaxmbd fit --problem joint --stance momentum`): the mass
bookkeeping against a model whose masses are changed, and the fit on subject01's strides."""

import dataclasses
import json

import numpy as np
import pytest
from helpers.paths import SUBJECT01

from jaxmbd import cli
from jaxmbd.biomech import whole_body
from jaxmbd.biomech.legs import legs
from jaxmbd.biomech.opensim_kinematics import ModelKinematics
from jaxmbd.biomech.sagittal import SagittalModel
from jaxmbd.datasets import read_osim
from jaxmbd.fitting.problems import foot_contact, joint_momentum, momentum_grf
from jaxmbd.fitting.problems.foot_contact_data import coordinate_splines

from helpers.interrupt import run_interrupted

IK, OSIM = (SUBJECT01 / "subject01_walk_IK.mot", SUBJECT01 / "subject01.osim")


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
    3.0 % BW, CoP 2.0 cm when written; the report says how the signals are coupled."""
    out = tmp_path / "joint"
    files = ["--ik", str(IK), "--grf", str(SUBJECT01 / "subject01_walk_grf.mot"), "--model", str(OSIM)]
    assert cli.main(["fit", "--problem", "joint", *files, "--stance", "momentum", "--out", str(out), "--no-progress"]) == 0
    report = json.loads((out / "fit_report.json").read_text())
    assert report["heldout_knee_rmse_deg"] < 2.0 and report["heldout_knee_rmse_deg"] < report["swing"]["replay_heldout_rmse_deg"]
    assert report["heldout_grf_vertical_r"] > 0.99 and report["heldout_grf_vertical_rms_pct_bw"] < 4.0
    assert report["heldout_cop_rms_m"] < 0.03 and "centre_of_pressure" in report
    assert "shank and foot masses enter both signals" in report["coupling"]
    stderr = {p["name"]: p["stderr"] for p in report["fit"]["parameters"]}
    assert 0 < stderr["bodies.shank.mass"] < 0.2 and (out / "joint_fit.png").is_file()


@pytest.mark.slow  # three runs of a short joint fit, about two minutes
def test_cli_joint_momentum_fit_resumes_after_an_interrupt(tmp_path, monkeypatch):
    """A momentum joint fit interrupted (Ctrl-C) after its second checkpoint write resumes to the
    report of the uninterrupted fit: the same parameters, standard errors and held-out figures."""
    files = ["--ik", str(IK), "--grf", str(SUBJECT01 / "subject01_walk_grf.mot"), "--model", str(OSIM)]
    argv = ["fit", "--problem", "joint", *files, "--stance", "momentum", "--max-iter", "3", "--no-progress", "--out"]
    assert cli.main([*argv, str(tmp_path / "full")]) == 0
    assert run_interrupted([*argv, str(tmp_path / "cut")], monkeypatch, after_writes=2) == 130
    assert not (tmp_path / "cut" / "fit_report.json").exists() and list((tmp_path / "cut").rglob("checkpoint.json"))
    assert cli.main(["fit", "--resume", str(tmp_path / "cut"), "--no-progress"]) == 0
    full, resumed = (json.loads((tmp_path / t / "fit_report.json").read_text()) for t in ("full", "cut"))
    assert resumed["fit"] == full["fit"] and resumed["coupling"] == full["coupling"]
    keys = [k for k in full if k.startswith(("heldout_", "train_")) or k == "strike_delay_s"]
    assert len(keys) >= 13 and [resumed[k] for k in keys] == [full[k] for k in keys]


def test_cli_refuses_the_momentum_stance_without_whole_body_motion(tmp_path, capsys):
    assert cli.main(["fit", "--problem", "joint", "--stance", "momentum", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "--stance momentum needs the motion of every body" in capsys.readouterr().err
    assert cli.main(["fit", "--problem", "contact", "--stance", "momentum", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "--stance applies to the joint problem" in capsys.readouterr().err
