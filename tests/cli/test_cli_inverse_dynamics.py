"""`jaxmbd inverse-dynamics`, called in-process through `jaxmbd.cli.main`."""

import json
import os

import numpy as np
import pytest

from jaxmbd.biomech import csu_leg
from jaxmbd.cli import main
from jaxmbd.datasets import read_storage

from helpers.paths import CSU, SHARED, SUBJECT01, needs_shared

CSU_REFERENCE = str(CSU / "refresults_leg2d.tsv")
OPENSIM = str(SUBJECT01)


def _error(capsys, argv):
    """Exit code and stderr of a failing command line (argparse errors exit via SystemExit)."""
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    return code, capsys.readouterr().err


def test_csu_end_to_end(tmp_path, monkeypatch):
    if os.path.isdir(SHARED):  # the lab's reference is found in the offline mirror
        monkeypatch.setenv("JAXMBD_DATA_MIRROR", str(SHARED))
    out = tmp_path / "csu"
    assert main(["inverse-dynamics", "--trial", "csu", "--refresults-settings", "--out", str(out)]) == 0
    with open(out / "inverse_dynamics_csu.csv") as f:
        header = f.readline().strip().split(",")
    assert header == ["time_s", *csu_leg.COLUMNS]
    data = np.loadtxt(out / "inverse_dynamics_csu.csv", delimiter=",", skiprows=1)
    assert data.shape == (301, 16) and np.all(np.isfinite(data))
    np.testing.assert_allclose(data[[0, -1], 0], [7.0, 10.0])
    report = json.loads((out / "report.json").read_text())
    assert report["form"] == "csu" and report["mass_kg"] == 67.2 and report["cutoff_hz"] == csu_leg.REFERENCE_CUTOFF
    if os.path.isfile(CSU_REFERENCE):  # the shared reference is found by default
        assert (out / "inverse_dynamics_csu.png").stat().st_size > 1000
        for joint in ("hip", "knee", "ankle"):
            assert report["comparison"][f"{joint}_moment_Nm_per_kg"]["r"] >= 0.99


def test_csu_data_file_and_mass(tmp_path):
    from jaxmbd.datasets import embedded_path

    data = str(embedded_path().joinpath("rawdata.txt"))
    out = tmp_path / "csu"
    assert main(["inverse-dynamics", "--trial", "csu", "--data", data, "--mass", "70", "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["mass_kg"] == 70.0 and report["cutoff_hz"] == 6.0 and "comparison" not in report


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--grf", "g.mot", "--model", "m.osim"], "--ik required"),
        (["--ik", "i.mot"], "--model required"),
        (["--trial", "csu", "--ik", "i.mot"], "--ik cannot be used with --trial csu"),
        (["--trial", "csu", "--setup", "s.xml"], "--setup cannot be used with --trial csu"),
        (["--ik", "i.mot", "--grf", "g.mot", "--model", "m.osim", "--data", "d.txt"], "--data goes with --trial csu"),
        (["--trial", "csu", "--mass", "-3"], "--mass must be positive"),
        (["--trial", "csu", "--data", "no/such/rawdata.txt"], "no such file"),
        (["--ik", "no.mot", "--grf", "no.mot", "--model", "no.osim"], "no such file"),
        (["--setup", "no/such/setup.xml"], "no such file"),
    ],
)
def test_argument_errors(tmp_path, capsys, argv, message):
    code, err = _error(capsys, ["inverse-dynamics", *argv, "--out", str(tmp_path / "o")])
    assert code == 2
    assert err.startswith("jaxmbd: error: ") and message in err and err.count("\n") == 1


def test_missing_out_is_a_usage_error(capsys):
    code, err = _error(capsys, ["inverse-dynamics", "--trial", "csu"])
    assert code == 2 and "--out" in err


@needs_shared
def test_opensim_form_against_opensim_id(tmp_path):
    """OpenSim's subject01 walk over the right stride, against OpenSim's own ID of the same files."""
    f = lambda name: os.path.join(OPENSIM, name)
    out = tmp_path / "id"
    argv = ["inverse-dynamics", "--ik", f("subject01_walk_IK.mot"), "--external-loads", f("subject01_walk_grf.xml"),
            "--model", f("subject01.osim"), "--t0", "0.618", "--t1", "1.853", "--reference", f("subject01_walk_ID.sto"),
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    sto = read_storage(out / "inverse_dynamics.sto")
    assert sto.columns == read_storage(f("subject01_walk_ID.sto")).columns and sto.in_degrees is False
    np.testing.assert_allclose(sto.time[[0, -1]], [0.616667, 1.85], atol=1e-5)  # OpenSim's findIndex: the sample at or before t0
    with open(out / "inverse_dynamics.csv") as fh:
        header = fh.readline().strip().split(",")
    assert header[0] == "time_s" and "hip_flexion_r_moment_Nm" in header and "pelvis_tx_force_N" in header
    report = json.loads((out / "report.json").read_text())
    for c, stats in report["comparison"].items():
        assert stats["r"] >= 0.99999 and stats["rms_rel"] <= 1e-4, (c, stats)
    assert report["warnings"] == [] and report["angle_unit_from"] == "the header's inDegrees"
    for png in ("inverse_dynamics_moments.png", "inverse_dynamics_forces.png"):
        assert (out / png).stat().st_size > 1000


def _walk_setup(path, t0, t1):
    """An InverseDynamicsTool setup of OpenSim's subject01 walk over [t0, t1] s (absolute paths)."""
    f = lambda name: os.path.join(OPENSIM, name)
    path.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000"><InverseDynamicsTool name="id">'
                    f"<model_file>{f('subject01.osim')}</model_file><time_range>{t0} {t1}</time_range>"
                    f"<external_loads_file>{f('subject01_walk_grf.xml')}</external_loads_file>"
                    f"<coordinates_file>{f('subject01_walk_IK.mot')}</coordinates_file>"
                    "<forces_to_exclude>Muscles</forces_to_exclude>"
                    "<lowpass_cutoff_frequency_for_coordinates>6</lowpass_cutoff_frequency_for_coordinates>"
                    "</InverseDynamicsTool></OpenSimDocument>\n")  # fmt: skip
    return str(path)


@needs_shared
def test_several_setups_run_in_one_batch_each_in_its_folder(tmp_path, capsys):
    """Two windows of the walk (different lengths) from two setups in one command: each trial's
    moments against OpenSim's own ID of the whole walk at the same samples, each in its own
    folder with its own report, and a list of them in the top report."""
    setups = [_walk_setup(tmp_path / "right.xml", 0.618, 1.853), _walk_setup(tmp_path / "early.xml", 0.3, 1.2)]
    out = tmp_path / "id"
    assert main(["inverse-dynamics", "--setup", *setups, "--out", str(out)]) == 0
    top = json.loads((out / "report.json").read_text())
    assert [t["folder"] for t in top["trials"]] == ["000_right", "001_early"] and [t["setup"] for t in top["trials"]] == setups
    reference = read_storage(os.path.join(OPENSIM, "subject01_walk_ID.sto"))
    for trial, (t0, t1) in zip(top["trials"], [(0.618, 1.853), (0.3, 1.2)]):
        sto = read_storage(out / trial["folder"] / "inverse_dynamics.sto")
        assert sto.time[0] <= t0 + 1e-9 and abs(sto.time[-1] - t1) < 0.02 and trial["samples"] == len(sto.time) and trial["warnings"] == 0
        rows = np.argmin(np.abs(np.asarray(reference.time)[:, None] - np.asarray(sto.time)[None]), axis=0)
        np.testing.assert_allclose(np.asarray(reference.time)[rows], sto.time, atol=1e-5)
        for c in ("hip_flexion_r_moment", "knee_angle_r_moment", "ankle_angle_l_moment", "pelvis_ty_force"):
            ours, theirs = np.asarray(sto.column(c)), np.asarray(reference.column(c))[rows]
            assert np.corrcoef(ours, theirs)[0, 1] > 0.9999 and np.sqrt(np.mean((ours - theirs) ** 2)) < 1e-3 * np.abs(theirs).max(), c
        assert json.loads((out / trial["folder"] / "report.json").read_text())["engine"]["batch"] >= 1
    assert "wrote 2 trials" in capsys.readouterr().out
    code, err = _error(capsys, ["inverse-dynamics", "--setup", *setups, "--ik", "x.mot", "--out", str(tmp_path / "bad")])
    assert code == 2 and "--ik name(s) one trial's files; with several --setup files each setup names its own" in err
