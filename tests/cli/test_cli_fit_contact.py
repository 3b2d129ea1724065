"""`jaxmbd fit --problem contact`: the report of the default run on the embedded CSU trial, its
resume, OpenSim files, and the options and inputs it refuses (before anything is compiled)."""

import json
import math

import numpy as np
import pytest

from jaxmbd import cli
from jaxmbd.fitting import optimize
from jaxmbd.fitting.problems import foot_contact

from helpers.interrupt import run_interrupted
from helpers.paths import SUBJECT01, needs_shared

FIGURES = [f"{tag}_{name}" for tag in ("train", "heldout")
           for name in ("grf_vertical_r", "grf_vertical_rms_pct_bw", "grf_ap_r", "grf_ap_rms_pct_bw", "cop_rms_m")]  # fmt: skip
FILES = ("fit_report.json", "fit_result.json", "parameters.csv", "history.csv", "grf_fit.png", "contact-fit.toml", "fit_config.json")
# Training vertical r of the default run measured 0.951 (docs/contact-fitting.md); a fit that
# lost the stance's shape (a wrong sign, side or unit) falls far below this.
TRAIN_VERTICAL_R_MIN = 0.93
# The heel-to-MT5 marker distance of the CSU foot is 0.174 m: a CoP error as large as the foot is off it.
FOOT_LENGTH = 0.174


def _report(out):
    return json.loads((out / "fit_report.json").read_text())


@pytest.mark.slow  # about 40 s: two starts of the fit
def test_default_contact_fit_report(tmp_path, capsys):
    out = tmp_path / "fit"
    assert cli.main(["fit", "--problem", "contact", "--out", str(out), "--no-progress"]) == 0
    report = _report(out)
    assert report["problem"] == "contact" and all((out / f).is_file() for f in FILES)
    for key in FIGURES:
        assert math.isfinite(report[key]), key
        assert -1.0 <= report[key] <= 1.0 if key.endswith("_r") else report[key] > 0.0, key
    assert report["train_grf_vertical_r"] > TRAIN_VERTICAL_R_MIN
    assert report["train_cop_rms_m"] < FOOT_LENGTH / 2 and report["heldout_cop_rms_m"] < FOOT_LENGTH / 2
    assert (report["train"]["t0_s"], report["train"]["t1_s"]) == pytest.approx((8.404, 9.173), abs=2e-3)
    assert (report["heldout"]["t0_s"], report["heldout"]["t1_s"]) == pytest.approx((7.20, 7.986), abs=2e-3)
    assert report["train"]["side"] == report["heldout"]["side"] == "r"
    # the fitted spheres (x from the foot's centre of mass) stay on the foot: from 3 cm behind the
    # heel marker to the toes, 9 cm past the MT5 marker
    stance = foot_contact.csu_stances()[1]
    assert stance.layout is not None
    heel, mt5 = stance.layout["heel"][0] - stance.com[0], stance.layout["forefoot"][0] - stance.com[0]
    fitted = {p["name"]: p["fitted"] for p in report["fit"]["parameters"]}
    for name in ("heel", "forefoot", "toe"):
        assert heel - 0.03 <= fitted[f"{name}.x"] <= mt5 + 0.09, name
    assert "held-out stance (r) 7.200-7.986 s: vertical r" in capsys.readouterr().out
    # docs/contact-fitting.md: the scan puts the markers 50 ms ahead of the plate, at the end of the
    # delays it tries (flagged); it lowers the training cost against the recorded timing
    costs = {e["delay_s"]: e["training_cost"] for e in report["delay_scan"]}
    assert report["kinematic_delay_s"] == pytest.approx(-0.05) and costs[-0.05] < 0.8 * costs[0.0]
    assert any("kinematic delay -50 ms is at the end of the delays tried" in w for w in report["warnings"])


@pytest.mark.slow  # three runs of a short fit's delay scan
def test_contact_resume_continues_to_the_same_numbers(tmp_path, monkeypatch):
    """A fit interrupted (Ctrl-C) in the second fit of its delay scan (after the 8th checkpoint
    write: the first delay's 5 iterations, then 3 of the second's) and resumed gives the report
    of the uninterrupted fit, and the first delay's fit is not run again."""
    argv = ["fit", "--problem", "contact", "--max-iter", "5", "--no-progress", "--out"]
    assert cli.main([*argv, str(tmp_path / "full")]) == 0
    assert run_interrupted([*argv, str(tmp_path / "cut")], monkeypatch, after_writes=8) == 130
    first, second = (foot_contact.delay_folder(tmp_path / "cut", d) for d in foot_contact.DELAYS[:2])
    assert json.loads((second / "start-0" / "checkpoint.json").read_text())["payload"]["iteration"] == 3
    real, checkpoints = optimize.write_atomic, []

    def counted(path, data):
        real(path, data)
        checkpoints.extend([path] if path.name == "checkpoint.json" else [])

    with monkeypatch.context() as m:
        m.setattr(optimize, "write_atomic", counted)
        assert cli.main(["fit", "--resume", str(tmp_path / "cut"), "--no-progress"]) == 0
    assert [p.parent for p in checkpoints[:2]] == [second / "start-0"] * 2  # its iterations 4 and 5
    assert not any(first in p.parents for p in checkpoints)
    full, resumed = _report(tmp_path / "full"), _report(tmp_path / "cut")
    assert resumed["fit"] == full["fit"] and resumed["delay_scan"] == full["delay_scan"]
    assert [resumed[k] for k in FIGURES] == [full[k] for k in FIGURES]
    assert (tmp_path / "cut" / "history.csv").read_text() == (tmp_path / "full" / "history.csv").read_text()


@pytest.mark.slow  # two starts of a short fit
def test_friction_option_sets_the_contacts_law(tmp_path):
    """`--friction tanh`: the fitted foot (contact-fit.toml) and the report carry smooth Coulomb
    friction with its smoothing velocity fitted, not the default bristle; `--delay` fixes the
    kinematic delay (no scan) and is saved for `--resume`."""
    out = tmp_path / "fit"
    argv = ["fit", "--problem", "contact", "--friction", "tanh", "--delay", "0.01", "--max-iter", "2", "--out", str(out), "--no-progress"]
    assert cli.main(argv) == 0
    report, toml = _report(out), (out / "contact-fit.toml").read_text()
    assert report["kinematic_delay_s"] == 0.01 and report["delay_scan"] == [] and "+10 ms later" in report["signals"]
    assert json.loads((out / "fit_config.json").read_text())["delay"] == 0.01
    assert "smooth Coulomb friction (tanh)" in report["model_class"] and 'friction = "tanh"' in toml
    assert "contact.smoothing" in {p["name"] for p in report["fit"]["parameters"]}
    assert json.loads((out / "fit_config.json").read_text())["friction"] == "tanh"


def test_delay_option_is_refused_by_the_swing_problem_and_beyond_the_markers(tmp_path, capsys):
    assert cli.main(["fit", "--delay", "0.02", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "--delay applies to the contact and joint problems" in capsys.readouterr().err
    assert cli.main(["fit", "--problem", "contact", "--delay", "100", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "--delay 100: the stances 8.404-9.173 and 7.200-7.986 s read that much later leave the kinematics" in capsys.readouterr().err


def test_friction_option_is_refused_by_the_swing_problem(tmp_path, capsys):
    assert cli.main(["fit", "--friction", "tanh", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "--friction applies to the contact and joint problems, not to the swing problem" in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "message"), [
    (["--swing-model", "linear"], "--problem contact does not take --swing-model"),
    (["--optimizer", "adam"], "--problem contact does not take --optimizer"),
    (["--ablation"], "--problem contact does not take --ablation"),
    (["--t0", "8.0"], "--problem contact does not take --t0"),
    (["--side", "l"], "--side l: a CSU trial has the right leg only"),
    (["--in-degrees", "yes"], "--in-degrees applies to OpenSim trials (with --ik or --setup), not to the CSU trial csu"),
    (["--grf", "walk_grf.mot"], "--grf applies to OpenSim trials"),
    (["--mass", "-3"], "--mass must be positive"),
    (["--train", "1", "2"], "--train 1 2: no complete stance of"),
    (["--train", "8.404", "9.173", "--heldout", "8.40", "9.17"], "--train and --heldout pick the same stance"),
])  # fmt: skip
def test_contact_options_refused(tmp_path, capsys, argv, message):
    assert cli.main(["fit", "--problem", "contact", "--out", str(tmp_path), "--no-progress", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "internal error" not in err


def test_contact_needs_the_grf_of_opensim_files(tmp_path, capsys):
    assert cli.main(["fit", "--problem", "contact", "--ik", "walk_ik.mot", "--model", "m.osim", "--out", str(tmp_path), "--no-progress"]) == 2
    assert "the contact problem needs the ground reactions too (--grf)" in capsys.readouterr().err


@needs_shared
def test_contact_grf_file_it_cannot_read(tmp_path, capsys):
    """A GRF file without ground-reaction columns: one error line naming the file, exit 2."""
    grf = tmp_path / "plates.mot"
    text = (SUBJECT01 / "subject01_walk_grf.mot").read_text()
    grf.write_text(text.replace("ground_force_v", "Fv").replace("ground_force_p", "COP").replace("ground_torque_", "T"))
    files = ["--ik", str(SUBJECT01 / "subject01_walk_IK.mot"), "--grf", str(grf), "--model", str(SUBJECT01 / "subject01.osim")]
    assert cli.main(["fit", "--problem", "contact", *files, "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert str(grf) in err and "no ground reaction columns" in err


@needs_shared
@pytest.mark.slow  # two starts of the fit on subject01
def test_contact_fit_of_opensim_files(tmp_path):
    """Any OpenSim trial by its three files: trained on the right foot, held out on the left, the
    numbers of docs/contact-fitting.md with the default bristle friction and the fitted kinematic
    delay of 35 ms (train vertical r 0.994, held out 0.919; AP r 0.75 / 0.85; CoP 5.8 / 6.5 cm),
    and the momentum predictor's section."""
    files = ["--ik", str(SUBJECT01 / "subject01_walk_IK.mot"), "--grf", str(SUBJECT01 / "subject01_walk_grf.mot"),
             "--model", str(SUBJECT01 / "subject01.osim")]  # fmt: skip
    assert cli.main(["fit", "--problem", "contact", *files, "--out", str(tmp_path), "--no-progress"]) == 0
    report = _report(tmp_path)
    assert (report["train"]["side"], report["heldout"]["side"]) == ("r", "l")
    assert report["kinematic_delay_s"] == pytest.approx(0.035)
    assert report["train_grf_vertical_r"] > 0.985 and report["heldout_grf_vertical_r"] > 0.91
    assert report["train_grf_ap_r"] > 0.72 and report["heldout_grf_ap_r"] > 0.84
    assert report["train_cop_rms_m"] < 0.065 and report["heldout_cop_rms_m"] < 0.075
    assert np.isfinite([report[k] for k in FIGURES]).all()
    momentum = report["momentum"]  # the whole-body momentum predictor on the same stances
    assert momentum["heldout_grf_vertical_r"] > 0.99 and momentum["heldout_grf_vertical_rms_pct_bw"] < 4.0
    assert momentum["heldout_grf_ap_r"] > 0.88 and 0.01 < momentum["strike_delay_s"] < 0.045


@needs_shared
def test_contact_setup_finds_the_files_and_the_loads(tmp_path, capsys):
    """`--setup` names the model, the IK and the ExternalLoads file (whose data file is the GRF),
    and the ExternalLoads file decides the feet: with its bodies swapped, the right foot's stance
    is the '1_' group's. A --train window that matches no stance is one error line listing the
    stances found there."""
    loads = (SUBJECT01 / "subject01_walk_grf.xml").read_text().replace("<datafile>", f"<datafile>{SUBJECT01}/", 1)
    swapped = loads.replace(">calcn_r<", ">X<").replace(">calcn_l<", ">calcn_r<").replace(">X<", ">calcn_l<")
    (tmp_path / "loads.xml").write_text(swapped)
    setup = tmp_path / "setup.xml"
    setup.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000"><InverseDynamicsTool name="id">'
                     f"<model_file>{SUBJECT01 / 'subject01.osim'}</model_file><coordinates_file>{SUBJECT01 / 'subject01_walk_IK.mot'}"
                     "</coordinates_file><external_loads_file>loads.xml</external_loads_file></InverseDynamicsTool></OpenSimDocument>\n")  # fmt: skip
    assert cli.main(["fit", "--problem", "contact", "--setup", str(setup), "--train", "0.1", "0.5", "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--train 0.1 0.5: no complete stance of" in err and "r foot" in err and "found (heel strike-toe-off s): 1.245-2.017" in err
