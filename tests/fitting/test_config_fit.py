"""`jaxmbd fit CONFIG.toml` (jaxmbd.fitting.fit_config, config_fit): the simulated target of a
config against the small-angle closed form of a damped pendulum, recovery of a known spring and
damper from noisy engine data, the command line on examples/pendulum-fit.toml, and the errors
that name the file, table and key before anything is compiled."""

import json
import math
import tomllib

import jax.numpy as jnp
import numpy as np
import pytest

from jaxmbd.cli import main
from jaxmbd.fitting import config_fit
from jaxmbd.fitting.fit_config import load_fit_config

from helpers import load_script
from helpers.paths import ROOT

EXAMPLE = ROOT / "examples" / "pendulum-fit.toml"
K, C = 2.0, 0.1  # the spring and damper the example's data were made with
HANGING = -math.pi / 2
# Small-angle closed form against the nonlinear engine at 0.02 rad: the neglected terms are
# ~A^3/6 (1e-6 rad) plus the phase drift they cause over 2 s; RK4 at 10 ms and the linear
# interpolation between saved steps add below 6e-6 rad.
CLOSED_FORM_TOL = 2e-5


def _config(tmp_path, csv_name, *, train="[[0.0, 2.0]]", heldout=None, initial="fitted", extra="", k0=1.4, c0=0.07):
    text = f"""
model = "pendulum"
[[force]]
type = "rotational_spring_damper"
name = "hinge_spring"
bodies = ["rod", "ground"]
theta0 = {HANGING!r}
[analysis]
type = "simulate"
dt = 0.01
initial = "{initial}"
[[target]]
name = "rod_angle"
file = "{csv_name}"
column = "rod_angle_deg"
unit = "deg"
coordinate = "rod.phi"
[[parameter]]
path = "forces.hinge_spring.k"
transform = "log"
initial = {k0}
unit = "N m/rad"
[[parameter]]
path = "forces.hinge_spring.c"
transform = "log"
initial = {c0}
unit = "N m s/rad"
[windows]
train = {train}
{f"heldout = {heldout}" if heldout else ""}
{extra}
"""
    path = tmp_path / "fit.toml"
    path.write_text(text)
    return path


def _write_csv(path, t, deg):
    np.savetxt(path, np.column_stack([t, deg]), delimiter=",", header="time_s,rod_angle_deg", comments="", fmt="%.9f")


def test_simulated_target_matches_small_angle_closed_form(tmp_path):
    """The config's pendulum released at rest 0.02 rad from hanging, its start assembled from
    the target (as every window's is), sampled off the step grid: theta(t) of the linear damped
    oscillator I theta'' + c theta' + (k + m g l/2) theta = 0, I = m l^2/3."""
    t = np.linspace(0.0, 2.0, 154)  # every 13 ms, off the 10 ms step grid
    _write_csv(tmp_path / "data.csv", t, np.zeros_like(t))
    cfg = load_fit_config(_config(tmp_path, "data.csv", initial="model"))
    amplitude, inertia, stiffness = 0.02, 1.0 / 3.0, K + 9.81 * 0.5
    omega, zeta = math.sqrt(stiffness / inertia), C / (2.0 * math.sqrt(stiffness * inertia))
    wd = omega * math.sqrt(1.0 - zeta**2)
    expected = HANGING + amplitude * np.exp(-zeta * omega * t) * (np.cos(wd * t) + zeta * omega / wd * np.sin(wd * t))
    model = cfg.params.apply(None, jnp.log(jnp.array([K, C])))
    (fitted,), sol = config_fit.Windows(cfg).predicted(model, cfg.train[0], [(HANGING + amplitude, 0.0)])
    assert int(sol.status) == 0
    np.testing.assert_allclose(np.asarray(fitted), expected, atol=CLOSED_FORM_TOL, err_msg="rod angle (rad)")


def test_a_second_target_in_other_units_leaves_the_standard_errors(tmp_path):
    """The rod angle fitted alone, then with a second target of 1e-6 weight (its rows all but
    zero, as a signal weighted in an unsuited unit): the same parameters and, each target with
    its own residual variance, the same standard errors to 1e-4. One pooled variance would make
    them 1.4 times smaller (the second target's rows doubling the count)."""
    data = load_script("examples/pendulum_fit_data.py", "pendulum_fit_data")
    t, deg = data.measured(seed=7, t1=1.0)
    _write_csv(tmp_path / "data.csv", t, deg)
    second = """
[[target]]
name = "rod_angle_again"
file = "data.csv"
column = "rod_angle_deg"
unit = "deg"
coordinate = "rod.phi"
weight = 1e-6
"""
    results = []
    for extra in ("", second):
        fit = config_fit.ConfigFit(load_fit_config(_config(tmp_path, "data.csv", train="[[0.0, 1.0]]", initial="measured", extra=extra)))
        results.append(fit.run(progress=False, max_iter=8))
    alone, both = results
    for name in alone.names:
        np.testing.assert_allclose(both.values[name], alone.values[name], rtol=1e-5)
        np.testing.assert_allclose(both.stderr[name], alone.stderr[name], rtol=1e-4)


@pytest.mark.slow  # a study (17 s)
def test_synthetic_recovery_within_three_standard_errors(tmp_path):
    """Engine data with k = 2 N m/rad, c = 0.1 N m s/rad and 0.5 deg of noise (another seed than
    the example's): the fit from 30 % below recovers both within 3 standard errors, with the
    start angle and rate fitted, and leaves residuals of the noise's size."""
    data = load_script("examples/pendulum_fit_data.py", "pendulum_fit_data")
    t, deg = data.measured(seed=7, t1=2.0)
    _write_csv(tmp_path / "data.csv", t, deg)
    fit = config_fit.ConfigFit(load_fit_config(_config(tmp_path, "data.csv")))
    result = fit.run(progress=False)
    assert result.status == "converged", result.message
    for name, truth in (("forces.hinge_spring.k", K), ("forces.hinge_spring.c", C)):
        se = result.stderr[name]
        assert 0 < se < 0.1 * truth, (name, se)
        assert abs(result.values[name] - truth) < 3 * se, (name, result.values[name], se)
    report, _ = config_fit.evaluate(fit, result)
    assert report["targets"]["rod_angle"]["train_rmse_deg"] == pytest.approx(0.5, abs=0.1)


def test_cli_writes_the_report_and_files_of_a_config_fit(tmp_path, capsys, monkeypatch):
    """`jaxmbd fit CONFIG.toml` on the example with measured window starts (fewer programs to
    compile than its fitted starts; the example as shipped is the slow test below): exit 0, the
    report's keys (RMSE per target with its unit, parameters with standard errors, warnings, the
    config echoed), the fit's files and the printed summary; the command keeps its compiled
    programs in the cache (`use_compilation_cache`, called once)."""
    import jaxmbd.biomech.cli

    cached = []
    monkeypatch.setattr(jaxmbd.biomech.cli, "use_compilation_cache", lambda: cached.append(1))
    text = EXAMPLE.read_text().replace('initial = "fitted"', 'initial = "measured"')
    text = text.replace('file = "data/', f'file = "{EXAMPLE.parent.as_posix()}/data/')
    config, out = tmp_path / "fit.toml", tmp_path / "out"
    config.write_text(text)
    assert main(["fit", str(config), "--out", str(out), "--no-progress"]) == 0
    report = json.loads((out / "fit_report.json").read_text())
    assert report["problem"] == "config"
    assert report["config"] == tomllib.loads(text)
    target = report["targets"]["rod_angle"]
    assert target["unit"] == "deg" and 0 < target["train_rmse_deg"] < 5 and 0 < target["heldout_rmse_deg"] < 5
    assert [w["set"] for w in report["windows"]] == ["train", "heldout"]
    assert all(w["status"] == "successful" for w in report["windows"])
    assert isinstance(report["warnings"], list)
    fitted = {p["name"]: p for p in report["fit"]["parameters"]}
    assert set(fitted) == {"forces.hinge_spring.k", "forces.hinge_spring.c"}
    assert all(p["stderr"] > 0 and p["unit"] for p in fitted.values())
    for name in ("fit_result.json", "parameters.csv", "history.csv", "fit_windows.png", "fit_config.json", "checkpoint.json"):
        assert (out / name).is_file(), name
    assert json.loads((out / "fit_config.json").read_text())["config"] == str(config.resolve())
    assert "rod_angle: train_rmse_deg" in capsys.readouterr().out
    assert cached == [1]


@pytest.mark.slow  # a study (30 s): the report's keys and files are checked by the test above
def test_cli_fits_the_example_within_three_standard_errors(tmp_path):
    """`jaxmbd fit examples/pendulum-fit.toml` as shipped (window starts fitted): the training
    RMSE at the data's 0.5 deg of noise, the held-out one below 1 deg and the example's known k
    and c within 3 standard errors."""
    out = tmp_path / "out"
    assert main(["fit", str(EXAMPLE), "--out", str(out), "--no-progress"]) == 0
    report = json.loads((out / "fit_report.json").read_text())
    assert report["config"] == tomllib.loads(EXAMPLE.read_text())
    target = report["targets"]["rod_angle"]
    assert target["train_rmse_deg"] == pytest.approx(0.5, abs=0.1)
    assert target["heldout_rmse_deg"] < 1.0
    assert all(w["status"] == "successful" for w in report["windows"])
    fitted = {p["name"]: p for p in report["fit"]["parameters"]}
    for name, truth in (("forces.hinge_spring.k", K), ("forces.hinge_spring.c", C)):
        assert abs(fitted[name]["fitted"] - truth) < 3 * fitted[name]["stderr"]


BAD_CONFIGS = [
    # (change to the config text, words the one error line must hold)
    (("initial = ", "integrater = \"rk4\"\ninitial = "), ("[analysis]", "`integrater`")),
    (('column = "rod_angle_deg"', 'column = "knee_deg"'), ("[[target]] 1", "`column`", "'knee_deg'")),
    (('unit = "deg"', 'unit = "furlong"'), ("[[target]] 1", "`unit`", "'furlong'")),
    (('unit = "deg"', 'unit = "mm"'), ("[[target]] 1", "`unit`", "not a unit of angle")),
    (('path = "forces.hinge_spring.k"', 'path = "forces.hinge.k"'), ("[[parameter]] 1", "`path`", "no force named 'hinge'")),
    (('path = "forces.hinge_spring.k"', 'path = "bodies.rod.colour"'), ("[[parameter]] 1", "`path`", "mass, inertia and com")),
    (('transform = "log"', 'transform = "exp"'), ("[[parameter]] 1", "`transform`", "'exp'")),
    (('model = "pendulum"', 'model = "pendulum"\nsolver = "rk4"'), ("top level", "`solver`")),
    (('model = "pendulum"', 'model = "leg.osim"'), ("model", "leg.osim", "--problem residual")),
    (("train = [[0.0, 2.0]]", "train = [[0.0, 9.0]]"), ("[windows]", "`train`", "not inside the samples")),
]


@pytest.mark.parametrize(("change", "words"), BAD_CONFIGS, ids=[w[1] for _, w in BAD_CONFIGS])
def test_bad_config_is_refused_naming_table_and_key(tmp_path, capsys, change, words):
    """One `jaxmbd: error:` line naming the file, table and key, exit 2, nothing written."""
    t = np.arange(0.0, 2.01, 0.01)
    _write_csv(tmp_path / "data.csv", t, np.zeros_like(t))
    path = _config(tmp_path, "data.csv")
    text = path.read_text()
    assert change[0] in text
    path.write_text(text.replace(change[0], change[1], 1))
    out = tmp_path / "out"
    assert main(["fit", str(path), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("jaxmbd: error: ")
    for word in (str(path), *words):
        assert word in err[0], (word, err[0])
    assert not out.exists()


def test_config_refuses_the_built_in_problems_options(capsys):
    assert main(["fit", str(EXAMPLE), "--problem", "residual", "--no-progress"]) == 2
    assert "not --problem" in capsys.readouterr().err


@pytest.mark.slow  # a long study (tens of seconds): run by scripts/slow-tests
def test_input_drives_its_coordinate(tmp_path):
    """An [[input]] prescribes the first rod of the double pendulum from a CSV column in deg:
    the simulated rod angle passes through the samples (the spline's knots), the target is the
    relative angle phi_rod1 - phi_rod2 and starts at the value it is given. (RK4 at 10 ms keeps
    the energy balance of this driven run to 1e-4 of its energy scale, not the default 1e-6.)"""
    t = np.linspace(0.0, 1.0, 101)
    thigh = -90.0 + 20.0 * np.sin(2 * np.pi * t)
    np.savetxt(tmp_path / "thigh.csv", np.column_stack([t, thigh]), delimiter=",", header="time,thigh_deg", comments="")
    _write_csv(tmp_path / "data.csv", t, np.zeros_like(t))
    text = _config(tmp_path, "data.csv", train="[[0.0, 1.0]]", initial="model").read_text()
    text = text.replace('model = "pendulum"', 'model = "double-pendulum"').replace('bodies = ["rod", "ground"]', 'bodies = ["rod1", "rod2"]')
    text = text.replace('coordinate = "rod.phi"', 'angle = ["rod1", "rod2"]').replace('initial = "model"', 'initial = "model"\nenergy_tolerance = 1e-4')
    text += '[[input]]\nfile = "thigh.csv"\ncolumn = "thigh_deg"\nunit = "deg"\ncoordinate = "rod1.phi"\n'
    (tmp_path / "fit.toml").write_text(text)
    cfg = load_fit_config(tmp_path / "fit.toml")
    model = cfg.params.apply(None, jnp.log(jnp.array([K, C])))
    (knee,), sol = config_fit.Windows(cfg).predicted(model, cfg.train[0], [(0.2, 0.0)])
    assert int(sol.status) == 0
    np.testing.assert_allclose(np.degrees(np.asarray(sol.q[:, 0, 2])), thigh, atol=1e-6, err_msg="prescribed rod1 angle (deg)")
    np.testing.assert_allclose(np.asarray(knee), np.asarray(sol.q[:, 0, 2] - sol.q[:, 1, 2]), atol=1e-12)
    assert float(knee[0]) == pytest.approx(0.2, abs=1e-9)


def test_opensim_storage_target_in_si_and_its_degrees_header_kept(tmp_path, capsys):
    """A .mot target (inDegrees=yes) is read through jaxmbd.datasets in rad; calling its angles
    "rad" is refused, naming the header."""
    from jaxmbd.datasets import write_storage

    t = np.linspace(0.0, 2.0, 201)
    write_storage(tmp_path / "ik.mot", t, ["rod_angle_deg"], np.full((len(t), 1), -60.0), in_degrees=True)
    path = _config(tmp_path, "ik.mot")
    target = load_fit_config(path).targets[0]
    np.testing.assert_allclose(target.time, t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(target.value, math.radians(-60.0), rtol=1e-12)
    path.write_text(path.read_text().replace('unit = "deg"', 'unit = "rad"', 1))
    assert main(["fit", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "[[target]] 1" in err and "`unit`" in err and "inDegrees=yes" in err


def test_swing_example_reads_the_embedded_trial():
    """examples/swing-fit.toml: file = "embedded:csu" gives the right leg's filtered signals; the
    knee flexion target in rad (flexed 45-65 deg at the training swing's toe-off, as
    `problems.knee_swing` finds it), three inputs as drivers, one degree of freedom left."""
    cfg = load_fit_config(ROOT / "examples" / "swing-fit.toml")
    (knee,) = cfg.targets
    assert knee.unit == "deg" and knee.factor == pytest.approx(math.pi / 180)
    at_toe_off = np.interp(cfg.train[0][0], knee.time, knee.value)
    assert math.radians(45) < at_toe_off < math.radians(65)
    assert cfg.model.ndof == 1
    assert [n for n in cfg.model.driver_names if n.startswith("input_")] == ["input_hip_x", "input_hip_y", "input_thigh_angle_deg"]


@pytest.mark.slow
def test_swing_example_predicts_the_heldout_swing(tmp_path):
    """`jaxmbd fit examples/swing-fit.toml`: the knee spring-damper fitted on one swing of the
    embedded trial predicts the other within the built-in swing fit's goal (held-out RMSE
    <= 2.5 deg; measured 1.3 deg). The default test_swing_example_reads_the_embedded_trial keeps
    the reading of the example."""
    out = tmp_path / "out"
    assert main(["fit", str(ROOT / "examples" / "swing-fit.toml"), "--out", str(out), "--no-progress"]) == 0
    knee = json.loads((out / "fit_report.json").read_text())["targets"]["knee"]
    assert knee["train_rmse_deg"] < 1.0
    assert knee["heldout_rmse_deg"] < 2.5
