"""Design sweeps (jaxmbd.fitting.sweep): samplers, closed-form slider-crank metrics, per-design
failure status, chunked CSV with resume, and a 2-device sharded run against a 1-device run."""

import argparse
import json
import math
import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest
from jaxmbd.fitting.sweep import cli as sweep_cli
from jaxmbd.fitting.sweep import Analysis, Design, Metrics, Variable, read_table, sweep
from jaxmbd.fitting.sweep.config import load_config

import jaxmbd

from helpers import constraint_jacobians
from helpers.paths import ROOT
# slider-crank (zoo defaults): crank 0.1 m about the origin, rod 0.3 m, zero offset,
# theta = 0.3 + 2 pi t. The crank-pin sits PIN0 past the crank's centre: crank = 0.05 + pin.
ROD, THETA0, OMEGA, HALF_CRANK = 0.3, 0.3, 2 * math.pi, 0.05
PIN = "joints.crank-pin.points_i[0]"
KIN = Analysis("kinematics", t1=1.0, dt=0.01)  # one crank turn


def _crank_design(n):
    return Design([Variable(PIN, 0.0, 0.4, n=n, name="pin", unit="m")])


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if a[k].dtype.kind == "f":
            np.testing.assert_allclose(a[k], b[k], rtol=1e-10, atol=1e-14, equal_nan=True, err_msg=k)
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


# samplers ------------------------------------------------------------------------------------------
def test_grid_has_every_combination_with_end_points():
    d = Design([Variable("a", 0.0, 1.0, n=3), Variable("b", -2.0, 2.0, n=5)])
    g = d.grid()
    assert g.shape == (15, 2)
    assert {tuple(r) for r in g} == {(a, b) for a in (0.0, 0.5, 1.0) for b in (-2.0, -1.0, 0.0, 1.0, 2.0)}


def test_lhs_puts_one_design_in_every_stratum_and_is_reproducible():
    d = Design([Variable("a", 1.0, 3.0), Variable("b", -1.0, 0.0), Variable("c", 0.0, 10.0)])
    n = 37
    x = d.lhs(n, seed=4)
    lo, hi = np.array([1.0, -1.0, 0.0]), np.array([3.0, 0.0, 10.0])
    strata = np.floor((x - lo) / (hi - lo) * n).astype(int)
    for k in range(3):
        assert sorted(strata[:, k]) == list(range(n))  # Latin property: each stratum exactly once
    np.testing.assert_array_equal(x, d.lhs(n, seed=4))
    assert not np.allclose(x, d.lhs(n, seed=5))


def test_random_and_table_samplers(tmp_path):
    d = Design([Variable("a", 1.0, 2.0, name="A"), Variable("b", 5.0, 6.0, name="B")])
    r = d.random(200, seed=1)
    assert r.shape == (200, 2) and np.all(r >= [1.0, 5.0]) and np.all(r <= [2.0, 6.0])
    np.testing.assert_array_equal(r, d.random(200, seed=1))
    assert not np.allclose(r, d.random(200, seed=2))
    (tmp_path / "t.csv").write_text("B,A\n5.5,1.25\n6.0,2.0\n")
    np.testing.assert_array_equal(d.sample("table", file=tmp_path / "t.csv"), [[1.25, 5.5], [2.0, 6.0]])
    with pytest.raises(jaxmbd.ModelError, match="columns"):
        (tmp_path / "u.csv").write_text("A\n1.0\n")
        d.table(tmp_path / "u.csv")


# physics -------------------------------------------------------------------------------------------
@pytest.mark.slow  # a study (15 s); the default set keeps the locking knee's near-singular flag and the pendulum sweep's closed form
def test_slider_crank_sweep_range_and_locking_against_closed_form(tmp_path):
    """Crank a < rod r, zero offset: the slider travels a + r to r - a, range 2a. Crank a > rod r:
    the rod cannot reach the slide line once a sin(theta) > r, so the design locks at
    theta = asin(r / a) and is flagged there (first saved time after it), the others untouched.
    Slow; the default set keeps `test_locking_knee_is_flagged_near_singular` (a failing design
    flagged at its time, the other untouched) and test_vmap's slider closed form."""
    design = _crank_design(9)  # crank 0.05 ... 0.45 m in 0.05 m steps; 0.30 (= rod) left out below
    values = design.grid()
    table = sweep(jaxmbd.models.slider_crank(), design, values, KIN, Metrics(coordinate="slider.x"),
                  out=tmp_path, chunk=4, progress=False)
    crank = HALF_CRANK + table["pin"]
    short, long_ = crank < ROD - 1e-9, crank > ROD + 1e-9
    assert short.sum() == 5 and long_.sum() == 3
    assert np.all(table["status"][short] == 0) and np.all(np.isnan(table["t_fail_s"][short]))
    # a sampled cycle (100 samples per turn) misses the extremes by at most ~a (2 pi / 100)^2 / 2
    np.testing.assert_allclose(table["slider.x_range"][short], 2 * crank[short], rtol=2e-3)
    assert np.all(table["status"][long_] != 0)
    assert np.all(table["status_message"][long_] != "successful")
    t_lock = (np.arcsin(ROD / crank[long_]) - THETA0) / OMEGA
    t_fail = table["t_fail_s"][long_]
    assert np.all(t_fail > t_lock) and np.all(t_fail <= t_lock + KIN.dt + 1e-12), (t_fail, t_lock)
    # away from locking the Jacobian keeps a margin; it shrinks as the crank approaches the rod
    assert np.all(np.diff(table["singularity_margin"][short]) < 0)
    assert np.all(table["max_violation"][short] < 1e-10)
    # the margin against numpy's SVD of Phi_q along one design's own kinematic run
    k = 2
    model = design.parameter_set(jaxmbd.models.slider_crank()).apply(None, values[k])
    sol = jaxmbd.kinematics(model, KIN.t1, KIN.dt)
    jacs = constraint_jacobians(model, sol.t, sol.q)
    smin = np.linalg.svd(np.asarray(jacs), compute_uv=False)[:, -1].min()
    np.testing.assert_allclose(table["singularity_margin"][k], smin, rtol=1e-8)
    units = json.loads((tmp_path / "units.json").read_text())
    assert units["motor_reaction_peak"] == "N m" and units["wrist-pin_force_rms"] == "N"
    assert units["slider.x_range"] == "m" and units["t_fail_s"] == "s" and units["pin"] == "m"


def test_pendulum_dynamics_sweep_against_energy_closed_form(tmp_path):
    """A rod (1 m, mass m, central inertia J) released at rest from the horizontal swings to the
    other horizontal (phi range pi) and, at the bottom, the hinge carries
    m g + m (L/2) w^2 with J_pivot w^2 = m g L: F = m g (1 + m L^2 / (2 J_pivot))."""
    design = Design([Variable("bodies.rod.mass", 0.5, 2.0, n=2), Variable("bodies.rod.inertia", 0.04, 0.2, n=2)])
    values = design.grid()
    table = sweep(jaxmbd.models.pendulum(), design, values, Analysis("simulate", t1=1.5, dt=0.005),
                  Metrics(coordinate="rod.phi", drivers=False, singularity=False), out=tmp_path, chunk=4, progress=False)
    m, j, g = table["bodies.rod.mass"], table["bodies.rod.inertia"], 9.81
    assert np.all(table["status"] == 0)
    np.testing.assert_allclose(table["rod.phi_range"], math.pi, rtol=2e-5)
    np.testing.assert_allclose(table["hinge_force_peak"], m * g * (1 + m / (2 * (j + m / 4))), rtol=3e-5)
    assert np.all(table["max_violation"] < 1e-7)


# execution -----------------------------------------------------------------------------------------
def test_resume_after_interruption_gives_the_uninterrupted_table(tmp_path):
    model, design = jaxmbd.models.slider_crank(), _crank_design(7)
    values = design.grid()
    full = sweep(model, design, values, KIN, out=tmp_path / "full", chunk=2, progress=False)
    # interrupted after two chunks, in the middle of writing the fifth row
    text = (tmp_path / "full" / "sweep.csv").read_text()
    lines = text.splitlines(keepends=True)
    cut = tmp_path / "cut"
    cut.mkdir()
    kept = lines[:5]
    header = kept[0].strip().split(",")
    first = kept[1].strip().split(",")
    first[header.index("motor_reaction_peak")] = "12345.0"  # a kept row must not be recomputed
    kept[1] = ",".join(first) + "\r\n"
    (cut / "sweep.csv").write_text("".join(kept) + lines[5][:10])
    (cut / "sweep_meta.json").write_text((tmp_path / "full" / "sweep_meta.json").read_text())
    with pytest.warns(UserWarning, match="dropping its last, cut line"):
        resumed = sweep(model, design, values, KIN, out=cut, chunk=2, resume=True, progress=False)
    assert resumed["motor_reaction_peak"][0] == 12345.0
    resumed["motor_reaction_peak"][0] = full["motor_reaction_peak"][0]
    _same(full, resumed)
    assert len(resumed["index"]) == 7
    with pytest.raises(jaxmbd.ModelError, match="cannot resume"):
        sweep(model, design, values, KIN, Metrics(joints=False), out=cut, resume=True, progress=False)


_SHARDED = textwrap.dedent("""
    import sys, jax
    jax.config.update("jax_enable_x64", True)
    import jaxmbd
    from jaxmbd.fitting.sweep import Analysis, Design, Variable, sweep
    assert jax.local_device_count() == 2, jax.local_devices()
    d = Design([Variable("joints.crank-pin.points_i[0]", 0.0, 0.4, n=7, name="pin")])
    sweep(jaxmbd.models.slider_crank(), d, d.grid(), Analysis("kinematics", t1=1.0, dt=0.01),
          out=sys.argv[1], chunk=3, progress=False)
    print("devices", jax.local_device_count())
""")


def test_processes_take_their_own_designs_and_merge_to_the_single_process_table(tmp_path, monkeypatch):
    """Under jax.distributed (faked: process_count 2), process p runs index % 2 == p into
    sweep-<p>.csv; merge_tables gives the one-process table."""
    from jaxmbd.fitting.sweep import merge_tables

    model, design = jaxmbd.models.slider_crank(), _crank_design(7)  # as the resume test just before: one compile
    one = sweep(model, design, design.grid(), KIN, out=tmp_path / "one", chunk=2, progress=False)
    monkeypatch.setattr(jax, "process_count", lambda: 2)
    for p in (0, 1):
        monkeypatch.setattr(jax, "process_index", lambda p=p: p)
        part = sweep(model, design, design.grid(), KIN, out=tmp_path / "two", chunk=2, progress=False)
        assert list(part["index"]) == list(range(p, 7, 2))
    assert not (tmp_path / "two" / "sweep.csv").exists()
    _same(one, merge_tables(tmp_path / "two"))


@pytest.mark.slow  # a long study (tens of seconds): run by scripts/slow-tests
def test_two_device_sharded_sweep_equals_one_device(tmp_path):
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "JAX_PLATFORMS": "cpu"}
    done = subprocess.run([sys.executable, "-c", _SHARDED, str(tmp_path / "two")], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "devices 2" in done.stdout
    design = _crank_design(7)
    one = sweep(jaxmbd.models.slider_crank(), design, design.grid(), KIN, out=tmp_path / "one", chunk=3, progress=False)
    two = read_table(tmp_path / "two" / "sweep.csv")
    _same(one, two)
    assert np.any(one["status"] != 0) and np.any(one["status"] == 0)


# command line --------------------------------------------------------------------------------------
def _parse(argv):
    parser = argparse.ArgumentParser()
    sweep_cli.add_parser(parser.add_subparsers())
    return parser.parse_args(argv)


def test_cli_config_runs_lhs_sweep_and_resumes(tmp_path, capsys, monkeypatch):
    """`jaxmbd sweep` of a Latin-hypercube config: the sampler's designs, the closed-form slider
    range, resume; each run keeps its compiled programs in the cache (`use_compilation_cache`)."""
    import jaxmbd.biomech.cli

    cached = []
    monkeypatch.setattr(jaxmbd.biomech.cli, "use_compilation_cache", lambda: cached.append(1))
    config = tmp_path / "crank-sweep.toml"
    config.write_text(textwrap.dedent(f"""
        model = "slider-crank"
        chunk = 4
        [analysis]
        type = "kinematics"
        t1 = 1.0
        dt = 0.01
        [[design]]
        path = "{PIN}"
        name = "pin"
        min = 0.0
        max = 0.2
        [sampler]
        kind = "lhs"
        n = 6
        seed = 3
        [metrics]
        coordinate = "slider.x"
        joints = false
    """))
    args = _parse(["sweep", str(config), "--out", str(tmp_path / "o"), "--no-progress"])
    args.run(args)
    table = read_table(tmp_path / "o" / "sweep.csv")
    np.testing.assert_array_equal(table["pin"], Design([Variable(PIN, 0.0, 0.2)]).lhs(6, seed=3)[:, 0])
    np.testing.assert_allclose(table["slider.x_range"], 2 * (HALF_CRANK + table["pin"]), rtol=2e-3)
    assert not any(k.endswith("_force_peak") for k in table)
    args = _parse(["sweep", str(config), "--out", str(tmp_path / "o"), "--resume", "--no-progress"])
    args.run(args)
    _same(table, read_table(tmp_path / "o" / "sweep.csv"))
    assert cached == [1, 1]
    assert "6 designs, 0 failed" in capsys.readouterr().out


def test_shipped_slider_knee_config_loads():
    model, design, values, analysis, metrics, _ = load_config(ROOT / "examples" / "slider-knee-sweep.toml")
    assert values.shape == (35, 2) and analysis.type == "kinematics" and metrics.coordinate == "shank.phi"
    pset = design.parameter_set(model)
    np.testing.assert_allclose(pset.z0, [0.04, 0.04])  # the defaults lever = guide_offset = 0.04 m


@pytest.mark.slow
def test_slider_knee_paths_match_the_builder_parameters(tmp_path):
    """The example's paths are the builder's `lever` and `guide_offset`: a swept design matches the
    knee rebuilt with those values (its own kinematic run). Not to round-off: the builder also
    re-places the housing along the thigh so that the knee starts straight, the path keeps it."""
    model, design, _, _, metrics, _ = load_config(ROOT / "examples" / "slider-knee-sweep.toml")
    analysis = Analysis("kinematics", t1=3.0, dt=0.1)  # half the 6 s cycle: full flexion
    table = sweep(model, design, [[0.045, 0.05]], analysis, metrics, out=tmp_path, progress=False)
    knee = jaxmbd.models.slider_knee
    sol = jaxmbd.kinematics(knee.slider_knee(lever=(0.0, 0.045), guide_offset=0.05), 3.0, 0.1)
    flexion = knee.knee_angle(sol.q)
    np.testing.assert_allclose(table["shank.phi_range"], np.ptp(flexion), rtol=2e-3)  # default design: 1.147 rad
    np.testing.assert_allclose(table["drive_reaction_peak"], np.abs(np.asarray(sol.driver_reactions)).max(), rtol=1e-2)  # default: 104 N


def test_bad_config_names_the_table(tmp_path):
    config = tmp_path / "bad.toml"
    config.write_text('model = "slider-crank"\n[[design]]\npath = "x"\nlow = 0\n')
    with pytest.raises(jaxmbd.ConfigurationError, match=r"\[\[design\]\]"):
        load_config(config)


def test_config_syntax_error_is_a_configuration_error(tmp_path):
    """A sweep config that is not TOML: ConfigurationError (a ValueError, not a ModelError)."""
    config = tmp_path / "broken.toml"
    config.write_text('model = = "slider-crank"\n')
    with pytest.raises(jaxmbd.ConfigurationError, match="broken.toml") as info:
        load_config(config)
    assert isinstance(info.value, ValueError) and not isinstance(info.value, jaxmbd.ModelError)


# sweep checks: near-singular postures and branch jumps ---------------------------------------------
KNEE_CONFIG = ROOT / "examples" / "slider-knee-sweep.toml"
LOCKING = [0.03, 0.03]  # lever = guide offset = 0.03 m: near locking at full flexion, t = 3 s
LOCKING_RUN = {"type": "kinematics", "t1": 3.5, "dt": 0.05}  # past the locking posture and the jump
LOCKING_METRICS = Metrics(coordinate="shank.phi", joints=False)


@pytest.fixture(scope="module")
def locking_run():
    """The locking design's own kinematic run (numpy SVD of its Phi_q, its coordinate jumps)."""
    model, design, _, _, _, _ = load_config(KNEE_CONFIG)
    m = design.parameter_set(model).apply(None, np.array(LOCKING))
    sol = jaxmbd.kinematics(m, LOCKING_RUN["t1"], LOCKING_RUN["dt"], throw=False)
    jacs = constraint_jacobians(m, sol.t, sol.q)
    smin = np.linalg.svd(np.asarray(jacs), compute_uv=False)[:, -1]
    jump = np.abs(np.diff(np.asarray(sol.q), axis=0)).max(axis=(1, 2))
    return model, design, np.asarray(sol.t), smin, jump, int(sol.status)


def test_locking_knee_is_flagged_near_singular(tmp_path, locking_run):
    """The engine passes the locking design (status 0); its margin (numpy SVD) dips to ~1e-8 at
    t = 3 s and Newton lands on the other branch at the next sample (a jump of hundreds of rad).
    The sweep flags it at the first sample below min_margin, and leaves the default design
    (margin 0.011, largest jump 0.03) alone."""
    model, design, t, smin, jump, engine_status = locking_run
    assert engine_status == 0 and smin.min() < 1e-6 and jump.max() > 10  # the failure is real, and missed
    t_near = t[np.argmax(smin < 1e-4)]
    assert t_near < t[1 + np.argmax(jump > 0.5)]
    both = sweep(model, design, [LOCKING, [0.04, 0.04]], Analysis(**LOCKING_RUN, min_margin=1e-4, max_jump=0.5),
                 LOCKING_METRICS, out=tmp_path, chunk=2, progress=False)
    assert list(both["status"]) == [10, 0] and both["status_message"][0] == "near-singular posture"
    np.testing.assert_allclose(both["t_fail_s"][0], t_near, atol=1e-12)
    assert np.isnan(both["t_fail_s"][1])
    # metrics stop before the flagged sample: no 1e12 N reaction, a knee range below pi
    assert both["drive_reaction_peak"][0] < 1e4 and both["shank.phi_range"][0] < 3.2


@pytest.mark.slow
def test_locking_knee_branch_jump_alone_and_unchecked(tmp_path, locking_run):
    """max_jump alone flags the locking design at the first sample after the jump; without
    checks it passes with a knee 'range' of hundreds of rad."""
    model, design, t, _, jump, _ = locking_run
    values = [LOCKING, [0.04, 0.04]]
    jumped = sweep(model, design, values, Analysis(**LOCKING_RUN, max_jump=0.5), LOCKING_METRICS,
                   out=tmp_path / "jump", chunk=2, progress=False)
    assert list(jumped["status"]) == [11, 0] and jumped["status_message"][0] == "branch jump"
    np.testing.assert_allclose(jumped["t_fail_s"][0], t[1 + np.argmax(jump > 0.5)], atol=1e-12)
    plain = sweep(model, design, values, Analysis(**LOCKING_RUN), LOCKING_METRICS, out=tmp_path / "plain",
                  chunk=2, progress=False)
    assert list(plain["status"]) == [0, 0] and plain["shank.phi_range"][0] > 100


# driver work and power, tracking, inverse dynamics on a measured motion ----------------------------
def _energy(model, sol):
    e = jaxmbd.energy(model, sol)
    return np.asarray(e["kinetic"] + e["gravity"])


@pytest.mark.slow  # a study (12 s); tracking and measured-motion inverse dynamics stay in the default set
def test_slider_crank_motor_work_and_peak_power_against_energy_change(tmp_path):
    """Ideal joints, gravity and the motor only: over half a crank turn the motor's work equals
    the change of kinetic + potential energy and its peak power the largest rate of change of
    that energy (central differences of the energy of the design's own kinematic run). Slow; the
    default set keeps the same balance in the engine (test_seed000's actuator work, test_inverse's
    four-bar power)."""
    design, analysis = _crank_design(2), Analysis("kinematics", t1=0.5, dt=0.005)
    table = sweep(jaxmbd.models.slider_crank(), design, [[0.05], [0.15]], analysis, out=tmp_path, chunk=2, progress=False)
    for row, pin in enumerate((0.05, 0.15)):
        m = design.parameter_set(jaxmbd.models.slider_crank()).apply(None, np.array([pin]))
        sol = jaxmbd.kinematics(m, analysis.t1, analysis.dt)
        total = _energy(m, sol)
        assert abs(total[-1] - total[0]) > 0.5  # the crank's and rod's centres rise
        np.testing.assert_allclose(table["motor_work"][row], total[-1] - total[0], rtol=1e-3)
        rate = np.gradient(total, np.asarray(sol.t))[1:-1]
        np.testing.assert_allclose(table["motor_power_peak"][row], np.abs(rate).max(), rtol=5e-3)
    units = json.loads((tmp_path / "units.json").read_text())
    assert units["motor_work"] == "J" and units["motor_power_peak"] == "W"


@pytest.mark.slow
def test_slider_knee_actuator_work_and_peak_power_against_energy_change(tmp_path):
    """The knee is conservative (gravity only) and driven by its actuator alone: the actuator's
    work over the flexion half-cycle equals the change of kinetic + potential energy (energy from
    the kinematic run), and its power the rate of that energy (central differences)."""
    model, design, _, _, _, _ = load_config(KNEE_CONFIG)
    analysis = Analysis("kinematics", t1=3.0, dt=0.01)
    table = sweep(model, design, [[0.04, 0.04], [0.045, 0.05]], analysis, Metrics(joints=False, singularity=False),
                  out=tmp_path, chunk=2, progress=False)
    for row, z in enumerate(([0.04, 0.04], [0.045, 0.05])):
        m = design.parameter_set(model).apply(None, np.array(z))
        sol = jaxmbd.kinematics(m, analysis.t1, analysis.dt)
        e = jaxmbd.energy(m, sol)
        total = np.asarray(e["kinetic"] + e["gravity"])
        assert total[-1] - total[0] > 1.0  # the shank is lifted: ~1.9 J
        np.testing.assert_allclose(table["drive_work"][row], total[-1] - total[0], rtol=1e-3)
        rate = np.gradient(total, np.asarray(sol.t))[1:-1]
        np.testing.assert_allclose(table["drive_power_peak"][row], np.abs(rate).max(), rtol=5e-3)
    units = json.loads((tmp_path / "units.json").read_text())
    assert units["drive_work"] == "J" and units["drive_power_peak"] == "W"


def test_tracking_rms_against_closed_form_slider_position(tmp_path):
    """Data = closed-form slider position x = a cos(theta) + sqrt(r^2 - a^2 sin^2 theta) plus
    0.01 m, sampled off the sweep's time grid: the tracking RMS is 0.01 m."""
    from jaxmbd.fitting.sweep import Tracking

    td = np.linspace(0.0, 1.0, 501)
    crank, theta = 0.1, THETA0 + OMEGA * td
    x = crank * np.cos(theta) + np.sqrt(ROD**2 - (crank * np.sin(theta)) ** 2)
    metrics = Metrics(drivers=False, joints=False, singularity=False,
                      tracking=[Tracking("slider.x", tuple(td), tuple(x + 0.01), name="slider")])
    table = sweep(jaxmbd.models.slider_crank(), _crank_design(2), [[0.05], [0.06]], KIN, metrics,
                  out=tmp_path, progress=False)
    np.testing.assert_allclose(table["slider_tracking_rms"][0], 0.01, rtol=1e-3)
    assert table["slider_tracking_rms"][1] > 0.012  # a longer crank misses the data


def test_inverse_dynamics_on_measured_motion_against_pendulum_closed_form(tmp_path):
    """The pendulum's angle measured as phi = -pi/2 + A sin(w t) (samples, spline): the moment the
    motion needs is J_pivot phi'' + m g (L/2) cos(phi), mass m swept (central inertia kept at
    1/12 kg m^2: J_pivot = 1/12 + m/4)."""
    from jaxmbd.fitting.sweep import Motion

    amp, w = 0.4, 2.0
    td = np.linspace(0.0, 3.0, 301)
    motion = Motion("rod", tuple(td), tuple(amp * np.sin(w * td)), offset=-math.pi / 2)
    design = Design([Variable("bodies.rod.mass", 1.0, 2.0, n=2)])
    analysis = Analysis("inverse_dynamics", t1=3.0, dt=0.01, motion=motion)
    table = sweep(jaxmbd.models.pendulum(angle=-math.pi / 2), design, design.grid(), analysis,
                  Metrics(coordinate="rod.phi", joints=False, singularity=False), out=tmp_path, progress=False)
    t = np.arange(301) * 0.01
    phi, phidd = -math.pi / 2 + amp * np.sin(w * t), -amp * w**2 * np.sin(w * t)
    for row, m in enumerate(table["bodies.rod.mass"]):
        torque = (1 / 12 + m / 4) * phidd + m * 9.81 * 0.5 * np.cos(phi)
        np.testing.assert_allclose(table["motion_reaction_peak"][row], np.abs(torque).max(), rtol=1e-4)
        np.testing.assert_allclose(table["motion_reaction_rms"][row], np.sqrt(np.mean(torque**2)), rtol=1e-4)
    np.testing.assert_allclose(table["rod.phi_range"], 2 * amp, rtol=1e-4)
    assert np.all(table["status"] == 0)
