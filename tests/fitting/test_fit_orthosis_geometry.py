"""The orthosis-geometry fit (jaxmbd.fitting.problems.orthosis_geometry): the orthosis hinge fitted to the healthy knee's
tibia path against the closed-form linear least-squares hinge, synthetic recovery of a known
hinge from noisy angles with a pair made unidentifiable on purpose, and (slow) the spring fit
against the virtual-work regression and the example script."""

import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

import jaxmbd
from jaxmbd.fitting import Parameter, least_squares
from jaxmbd.fitting.problems import orthosis_geometry as og
from jaxmbd.geometry import rotation_matrix
from jaxmbd.models import orthosis_knee as ok

from helpers import load_script, mechanical_energy_rate
# Newton to |Phi| < 1e-12 and LM to a gradient of 1e-10: fitted points agree to well below a um.
POINT_TOL = 1e-7
NOISE = math.radians(0.5)  # the angle noise
RECOVERY_RTOL = 0.01  # the 1 %


@pytest.fixture(scope="module")
def stride():
    return og.stride_flexion()


def _healthy_translation(theta):
    """Closed-form translations d (n, 2) of the healthy tibia (p -> R p + d), circle intersections."""
    return np.array([ok.healthy_pose(ok.KNEE, x)["d"] for x in theta])


@pytest.mark.slow
def test_hinge_fit_matches_closed_form_least_squares(stride):
    """LM on the jaxmbd kinematics of the orthosis finds the hinge points of the linear least
    squares d ~ h_f - R h_t on the closed-form four-bar poses; the deviation measure falls from
    the seed-002 default's 6.2 % to that least-squares residual."""
    t, theta = stride
    result, _, report, motions = og.fit_geometry(t, theta, "pivot+attachment")
    assert result.status == "converged"
    femur, tibia = og.closed_form_hinge(theta, _healthy_translation(theta))
    np.testing.assert_allclose(og.hinge_points(result.values), (femur, tibia), atol=POINT_TOL)
    # the default hinge: the number examples/seed002_orthosis_knee.py reports
    assert report["before"]["deviation"] == pytest.approx(0.0624, abs=5e-4)
    rot = np.array([rotation_matrix(-x) for x in theta])
    gap = np.linalg.norm(femur - rot @ tibia - _healthy_translation(theta), axis=1)
    assert report["after"]["max_distance_mm"] == pytest.approx(1e3 * gap.max(), abs=1e-4)
    assert report["after"]["deviation"] < 0.1 * report["before"]["deviation"]
    # the fitted motion is a rotation about the hinge: every tibia point keeps its distance
    q, (fitted_femur, fitted_tibia) = motions["after"], og.hinge_points(result.values)
    for p in (ok.KNEE.ankle, ok.KNEE.tuberosity):
        r = np.linalg.norm(ok.tibia_point(q, ok.KNEE, p) - fitted_femur, axis=1)
        np.testing.assert_allclose(r, np.linalg.norm(np.asarray(p) - fitted_tibia), atol=1e-9)


@pytest.mark.slow  # a long study (tens of seconds): run by scripts/slow-tests
def test_synthetic_hinge_recovery_and_unidentifiable_pair(stride):
    """Known hinge (chosen, every coordinate >= 10 mm from 0) -> tibia plateau path at the true
    flexions; the fit is driven by the flexions with 0.5 deg noise and starts 30 % away. The weld
    point of the tibia along its axis (strap) shifts the tibia like the hinge's tibia point along
    the same axis: that pair is made unidentifiable on purpose and must be flagged, while the
    other hinge coordinates and the pair's difference are recovered within 1 %."""
    t, theta = stride
    truth = {"hinge_femur": (-0.012, -0.024), "hinge_tibia": (-0.010, -0.028)}
    strap_truth = -0.08  # the default weld point (tibia frame x, m): 8 cm proximal of the tibia's centre
    exact = og.geometry_parameters(og.motion_model(t, theta), start=truth)
    plateau = ok.KNEE.tibia_top  # the marker next to the knee, least moved by angle noise
    target = np.asarray(og.tibia_points(jnp.asarray(og.orthosis_motion(exact, exact.z0, t)), plateau))
    noisy = theta + NOISE * np.random.default_rng(0).standard_normal(theta.shape)
    strap = Parameter("joints.strap.points_i[0]", initial=1.3 * strap_truth, unit="m", transform=("box", -0.2, 0.0))
    start = {k: 1.3 * np.asarray(v) for k, v in truth.items()}
    params = og.geometry_parameters(og.motion_model(t, noisy), start=start, extra=[strap])
    result = least_squares(og.path_residuals(params, t, target, point=plateau), params, progress=False)
    v = result.values
    for name, value in (("hinge_femur[0]", -0.012), ("hinge_femur[1]", -0.024), ("hinge_tibia[0]", -0.010)):
        assert v[name] == pytest.approx(value, rel=RECOVERY_RTOL), name
        assert abs(v[name] - value) < 4 * result.stderr[name] + 1e-12, name
    # only the difference of the pair is seen: tibia point along the axis minus weld point
    assert v["hinge_tibia[1]"] - v["joints.strap.points_i[0]"] == pytest.approx(-0.028 - strap_truth, rel=RECOVERY_RTOL)
    assert abs(v["hinge_tibia[1]"] + 0.028) > 0.05 * 0.028  # and the fit did not find the truth by luck
    flagged = [w for w in result.identifiability if "hinge_tibia[1]" in w and "joints.strap.points_i[0]" in w]
    assert flagged, result.identifiability
    assert not any("hinge_femur" in w or "hinge_tibia[0]" in w for w in result.identifiability)
    # the residual is the angle noise seen at the plateau: ~0.5 deg times its distance from the hinge
    lever = np.linalg.norm(np.asarray(plateau) - np.array(truth["hinge_tibia"]))
    rms = np.linalg.norm(result.residuals)  # RMS plateau distance (m), see path_residuals
    assert 0.7 * NOISE * lever < rms < 1.3 * NOISE * lever


_energy_rate = mechanical_energy_rate


@pytest.mark.slow
@pytest.mark.parametrize("spring", og.SPRINGS)
def test_spring_fit_matches_virtual_work_regression(stride, spring):
    """With the closed-form hinge, the unsprung screw force balances the rate of mechanical energy
    (F dL/dt = dE/dt); by virtual work a spring adds k (theta - rest) / (dL/dtheta) or k (L - rest)
    (closed-form slider-crank), so the RMS-optimal spring is a linear regression: LM on inverse
    dynamics finds it, and the sprung force equals the unsprung one plus that term."""
    t, theta = stride
    femur, tibia = og.closed_form_hinge(theta, _healthy_translation(theta))
    geometry = og.geometry_parameters(og.motion_model(t, theta), start={"hinge_femur": femur, "hinge_tibia": tibia})
    result, _, report, forces = og.fit_spring(geometry, geometry.z0, t, theta, spring)
    lengths, dl = ok.screw_length(og.chain_geometry(femur, tibia), theta)
    np.testing.assert_allclose(forces["lengths"], lengths, atol=1e-15)

    bare, _ = og.screw_model(geometry, geometry.z0, t, theta)
    sol = jaxmbd.kinematics(bare, float(t[-1]), float(t[1] - t[0]))
    np.testing.assert_allclose(ok.knee_flexion(np.asarray(sol.q[:, 0])), theta, atol=1e-9)
    f0 = forces["without"]
    rate = jaxmbd.Spline(t, lengths)
    ldot = np.asarray(jnp.stack([rate(x)[1] for x in t]))
    power = f0 * ldot
    np.testing.assert_allclose(power, _energy_rate(bare, sol), atol=1e-8 * np.abs(power).max())

    k, rest = og.closed_form_spring(f0, theta, lengths, dl, spring)
    name = "rest_flexion" if spring == "rotational" else "rest_length"
    assert result.values["k"] == pytest.approx(k, rel=1e-6)
    assert result.values[name] == pytest.approx(rest, rel=1e-6)
    term = k * (theta - rest) / dl if spring == "rotational" else k * (lengths - rest)
    np.testing.assert_allclose(forces["with"], f0 + term, atol=1e-8 * np.abs(f0).max())
    assert k > 0 and report["rms_force_N"]["with"] < 0.9 * report["rms_force_N"]["without"]


@pytest.mark.slow
def test_example_writes_report_and_figures(tmp_path):
    module = load_script("examples/fit_orthosis_geometry.py", "fit_orthosis_example")
    report = module.main(["--out", str(tmp_path)])
    saved = json.loads((tmp_path / "fit_report.json").read_text())
    assert saved["geometry"]["pivot+attachment"]["after"]["deviation"] < 0.15
    assert report["geometry"]["pivot"]["before"]["deviation"] == pytest.approx(0.0624, abs=5e-4)
    for name in ("tibia_path.png", "deviation.png", "screw_force.png"):
        assert (tmp_path / name).stat().st_size > 1000
