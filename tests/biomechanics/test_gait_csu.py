"""Planar leg inverse dynamics of the Cleveland State trial (jaxmbd.biomech.csu_leg) against the lab's
own Winter-style 2-D inverse dynamics (leg2d.m's regression output refresults_leg2d.tsv)."""


import numpy as np
import pytest

from jaxmbd.biomech import csu_leg

from helpers.paths import CSU, needs_shared

REFERENCE = str(CSU / "refresults_leg2d.tsv")
needs_reference = needs_shared


@pytest.fixture(scope="module")
def reference_run():
    """One kinematics run with the settings the reference was made with."""
    return csu_leg.inverse_dynamics_csu(cutoff=csu_leg.REFERENCE_CUTOFF, fractions=csu_leg.REFERENCE_FRACTIONS)


@pytest.fixture(scope="module")
def winter_run():
    """One run with Winter's fractions at 6 Hz (same shapes as `reference_run`: no recompile)."""
    return csu_leg.inverse_dynamics_csu()


def test_filter_is_zero_lag_with_derivatives():
    t = 7.0 + np.arange(301) / 100.0
    x = np.sin(2 * np.pi * 1.0 * t)
    y, yd, ydd = csu_leg.winter_filtfilt(t, x, 6.0)
    mid = slice(50, -50)
    np.testing.assert_allclose(y[mid], x[mid], atol=2e-3)  # 1 Hz passes with no lag
    np.testing.assert_allclose(yd[mid], 2 * np.pi * np.cos(2 * np.pi * t[mid]), atol=0.05 * 2 * np.pi)
    np.testing.assert_allclose(ydd[mid], -((2 * np.pi) ** 2) * x[mid], atol=0.1 * (2 * np.pi) ** 2)
    noise = np.sin(2 * np.pi * 30.0 * t)
    assert np.max(np.abs(csu_leg.winter_filtfilt(t, noise, 6.0)[0][mid])) < 0.05


def test_model_structure_and_solution(winter_run):
    r = winter_run
    assert r.model.body_names == ("thigh", "shank", "foot")
    assert r.model.ndof == 0
    assert set(r.solution.driver_names) == {"knee", "ankle", "hip_x", "hip_y", "thigh_angle", "knee_angle", "ankle_angle"}
    assert r.time.shape == (301,) and r.moments.shape == (301, 3) and r.forces.shape == (301, 6)
    assert np.all(np.isfinite(r.table()))
    assert float(np.max(np.asarray(r.solution.position_violation))) < 1e-9
    # the hip point follows the filtered greater trochanter
    q = np.asarray(r.solution.q)
    lt = r.kinematics.length["thigh"]
    hip = q[:, 0, :2] - 0.433 * lt * np.column_stack([np.cos(q[:, 0, 2]), np.sin(q[:, 0, 2])])
    np.testing.assert_allclose(hip, r.kinematics.marker("RGTRO"), atol=1e-9)
    # segments="markers": the knee is at the filtered lateral epicondyle
    knee = q[:, 1, :2] - 0.433 * r.kinematics.length["shank"] * np.column_stack([np.cos(q[:, 1, 2]), np.sin(q[:, 1, 2])])
    np.testing.assert_allclose(knee, r.kinematics.marker("RLEK"), atol=1e-9)
    # stance: the ankle force on the foot is about minus the ground reaction (the foot is light)
    stance = r.kinematics.grf[:, 1] > 300
    np.testing.assert_allclose(r.forces[stance, 5], -r.kinematics.grf[stance, 1] / r.mass, atol=0.5)


def test_mass_validation(winter_run):
    assert winter_run.mass == 67.2
    with pytest.raises(ValueError, match="mass"):
        csu_leg.leg_model(winter_run.kinematics, mass=-1.0)


def _stats(result):
    return csu_leg.compare_reference(result, REFERENCE)


@needs_reference
def test_kinematics_match_reference_exactly(reference_run):
    stats = _stats(reference_run)
    for c in csu_leg.COLUMNS[:6]:  # angles and angular velocities come straight from the filter
        assert stats[c]["rms"] < 1e-6, (c, stats[c])


@needs_reference
def test_moments_and_forces_match_reference(reference_run):
    """Acceptance: hip and knee moments at r >= 0.99. Reached (float64, CPU), segments="markers":
    hip r 0.9980 RMS 0.011 N m/kg, knee r 0.9998 RMS 0.005, ankle r 0.999999 RMS 0.0009; forces
    r >= 0.9996, RMS <= 0.02 N/kg. The rest: the reference's centres of mass move with the marker
    distances, ours are fixed in the segments."""
    stats = _stats(reference_run)
    for joint in ("hip", "knee"):
        assert stats[f"{joint}_moment_Nm_per_kg"]["r"] >= 0.99, stats[f"{joint}_moment_Nm_per_kg"]
    assert stats["hip_moment_Nm_per_kg"]["r"] >= 0.997 and stats["knee_moment_Nm_per_kg"]["r"] >= 0.9995
    assert stats["ankle_moment_Nm_per_kg"]["r"] >= 0.99999
    for joint, rms in (("hip", 0.015), ("knee", 0.007), ("ankle", 0.002)):
        assert stats[f"{joint}_moment_Nm_per_kg"]["rms"] < rms, (joint, stats[f"{joint}_moment_Nm_per_kg"])
        for axis in ("Fx", "Fy"):
            s = stats[f"{joint}_{axis}_N_per_kg"]
            assert s["r"] >= 0.9995 and s["rms"] < 0.025, (joint, axis, s)


@needs_reference
def test_rigid_segments_match_reference():
    """segments="rigid" (revolute knee and ankle at the mean marker distances): hip r 0.9917 RMS
    0.023 N m/kg, knee r 0.9994 RMS 0.008, ankle r 0.99998 RMS 0.010; forces r >= 0.9986."""
    result = csu_leg.inverse_dynamics_csu(cutoff=csu_leg.REFERENCE_CUTOFF, fractions=csu_leg.REFERENCE_FRACTIONS, segments="rigid")
    assert result.solution.reaction_names[:2] == ("knee", "ankle")
    stats = _stats(result)
    for joint in csu_leg.JOINTS:
        assert stats[f"{joint}_moment_Nm_per_kg"]["r"] >= 0.99
        assert stats[f"{joint}_moment_Nm_per_kg"]["rms"] < 0.03
        for axis in ("Fx", "Fy"):
            assert stats[f"{joint}_{axis}_N_per_kg"]["r"] >= 0.998


@needs_reference
def test_winter_fractions_differ_from_reference_as_expected(winter_run):
    """With Winter's fractions at 6 Hz (what leg2d documents) the ankle still agrees closely,
    the knee and hip less (the reference used the foot's fractions on every segment, 4 Hz):
    hip r 0.948, knee r 0.996, ankle r 0.9995 (segments="markers")."""
    stats = _stats(winter_run)
    assert stats["ankle_moment_Nm_per_kg"]["r"] > 0.999
    assert stats["knee_moment_Nm_per_kg"]["r"] > 0.99
    assert stats["hip_moment_Nm_per_kg"]["r"] > 0.9


def test_write_csv(tmp_path, winter_run):
    path = winter_run.write_csv(tmp_path / "csu.csv")
    with open(path) as f:
        header = f.readline().strip().split(",")
    assert header == ["time_s", *csu_leg.COLUMNS]
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 0], winter_run.time)
    np.testing.assert_allclose(data[:, 1:], winter_run.table(), rtol=1e-8, atol=1e-12)


def test_missing_marker_is_an_error():
    import dataclasses

    from jaxmbd.datasets import load_default

    trial = load_default()
    bad = dataclasses.replace(trial, marker_names=("RSHO", "RGTRO", "RLEK", "RLM", "RHEE", "TOE"))
    with pytest.raises(ValueError, match="RMT5"):
        csu_leg.leg_kinematics(bad)
