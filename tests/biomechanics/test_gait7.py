"""The 7-body sagittal gait model: .osim reading, model structure, a static check against
closed-form joint moments, and inverse dynamics of OpenSim's subject01 walk against OpenSim's
own ID result."""

import csv
import math
import os

import numpy as np
import pytest

import jaxmbd
from jaxmbd.biomech import gait7_trial
from jaxmbd.datasets import read_osim
from jaxmbd.biomech.gait7 import BODIES, COORDINATES, gait7, pose, segments_from_osim, segments_winter

from helpers.paths import SHARED_ABSENT, SUBJECT01, needs_shared

DATA = str(SUBJECT01)
needs_data = needs_shared
OSIM = os.path.join(DATA, "subject01.osim")
G = 9.80665
# Right stride (heel strike to heel strike) of subject01_walk.
STRIDE = (0.618, 1.853)
# Static moments: positions solved to 1e-12, loads of O(700 N): N m.
STATIC_TOL = 1e-7


def _cross(r, f):
    return r[0] * f[1] - r[1] * f[0]


@needs_data
def test_osim_bodies_match_inertials_csv():
    osim = read_osim(OSIM)
    with open(os.path.join(DATA, "subject01_body_inertials.csv")) as fh:
        rows = [r for r in csv.DictReader(fh) if r["body"] != "TOTAL"]
    assert len(rows) == len(osim.bodies)
    for r in rows:
        b = osim.bodies[r["body"]]
        assert b.mass == pytest.approx(float(r["mass_kg"]), abs=1e-5)
        np.testing.assert_allclose(b.com, [float(v) for v in r["com_xyz_m"].split()], atol=1e-12)
        np.testing.assert_allclose(b.inertia[:3], [float(v) for v in r["inertia_xx_yy_zz_xy_xz_yz_kgm2"].split()[:3]], atol=1e-12)
    assert osim.total_mass == pytest.approx(72.6, abs=1e-3)
    knee = osim.joints["knee_r"]
    assert (knee.parent.body, knee.child.body, knee.coordinates) == ("femur_r", "tibia_r", ("knee_angle_r",))
    # hip to knee 0.454 m and knee to ankle 0.425 m in the default pose (README)
    assert float(np.linalg.norm(knee.translation(0.0)[:2])) == pytest.approx(0.454, abs=1e-3)
    assert -osim.joints["ankle_r"].parent.translation[1] == pytest.approx(0.425, abs=1e-3)


def test_structure_21_coordinates_9_drivers_zero_dof():
    model = gait7(segments_winter(70.0, 0.45, 0.43, 0.25, 0.8))
    assert model.body_names == BODIES
    assert 3 * model.nbody == 21
    assert sorted(n for g in model.drivers for n in g.names) == sorted(COORDINATES)
    assert model.ndof == 0
    assert tuple(n for g in model.joints for n in g.names) == ("hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l")


def test_moving_knee_model_has_13_drivers_zero_dof():
    seg = segments_winter(70.0, 0.45, 0.43, 0.25, 0.8)
    knee = {side: (((0.0, 0.0), 0.45), ((0.15, -0.45), 0.15)) for side in ("r", "l")}
    model = gait7(seg, knee_distances=knee)
    assert 3 * model.nbody == 21 and model.ndof == 0
    names = [n for g in model.drivers for n in g.names]
    assert len(names) == 13 and {"knee_r_a", "knee_r_b", "knee_l_a", "knee_l_b"} <= set(names)
    assert "knee_r" not in [n for g in model.joints for n in g.names]


@needs_data
def test_lumped_masses_sum_to_body_mass():
    seg = segments_from_osim(read_osim(OSIM), lumbar_angle=-0.3)
    assert seg.total_mass == pytest.approx(72.6, abs=1e-3)
    assert seg.foot.mass == pytest.approx(0.0966 + 1.2074 + 0.2092, abs=1e-3)


def test_static_single_support_matches_closed_form():
    """Standing still on the right foot, the centre of pressure under the whole-body centre of
    mass: each joint moment balances gravity and the ground reaction on the segments below it;
    the pelvis residuals vanish."""
    seg = segments_winter(70.0, 0.45, 0.43, 0.25, 0.8)
    coords = dict(pelvis_tilt=0.05, pelvis_tx=0.3, pelvis_ty=0.95, hip_flexion_r=0.2, knee_angle_r=-0.35, ankle_angle_r=0.1,
                  hip_flexion_l=-0.3, knee_angle_l=-0.6, ankle_angle_l=-0.2)  # fmt: skip
    q = pose(seg, coords)
    masses = np.array([seg.hat.mass] + [seg.thigh.mass, seg.shank.mass, seg.foot.mass] * 2)
    com = masses @ q[:, :2] / masses.sum()
    weight = masses.sum() * G
    cop = np.array([com[0], -0.05])
    model = gait7(seg, coords, {"r": {"fx": 0.0, "fy": weight, "px": cop[0], "py": cop[1]}}, q0=q)
    sol = jaxmbd.kinematics(model, 0.02, 0.01)
    np.testing.assert_allclose(sol.q[0], q, atol=1e-9)
    drv = dict(zip(sol.driver_names, np.asarray(sol.driver_reactions[0])))

    def joint(name):  # global joint centre from the pose
        th = {"hip": 0, "knee": 1, "ankle": 2}
        kind, side = name.split("_")
        o = np.array([coords["pelvis_tx"], coords["pelvis_ty"]])
        a = coords["pelvis_tilt"]
        rot = lambda ang, p: np.array([math.cos(ang) * p[0] - math.sin(ang) * p[1], math.sin(ang) * p[0] + math.cos(ang) * p[1]])
        p = o + rot(a, seg.hat.distal)
        for seg_i, (s, c) in enumerate(((seg.thigh, "hip_flexion"), (seg.shank, "knee_angle"))):
            if th[kind] == seg_i:
                return p
            a += coords[f"{c}_{side}"]
            p = p + rot(a, s.distal)
        return p

    for side, k in (("r", 0), ("l", 3)):
        grf = side == "r"
        for kind, first, name in (("hip", 1, "hip_flexion"), ("knee", 2, "knee_angle"), ("ankle", 3, "ankle_angle")):
            centre = joint(f"{kind}_{side}")
            moment = sum(_cross(q[k + b, :2] - centre, (0.0, -masses[k + b] * G)) for b in range(first, 4))
            if grf:
                moment += _cross(cop - centre, (0.0, weight))
            # the driver torque on the distal segment balances the external moment on it
            assert drv[f"{name}_{side}"] == pytest.approx(-moment, abs=STATIC_TOL)
    for name in ("pelvis_tx", "pelvis_ty", "pelvis_tilt"):
        assert drv[name] == pytest.approx(0.0, abs=STATIC_TOL)


@pytest.fixture(scope="module")
def trial():
    if not os.path.isdir(DATA):
        pytest.skip(SHARED_ABSENT)
    result = gait7_trial.inverse_dynamics_trial(
        os.path.join(DATA, "subject01_walk_IK.mot"), os.path.join(DATA, "subject01_walk_grf.mot"), OSIM, *STRIDE
    )
    return result, gait7_trial.compare(result, os.path.join(DATA, "subject01_walk_ID.sto"))


@needs_data
@pytest.mark.parametrize("joint", ["hip_flexion_r_moment", "knee_angle_r_moment", "ankle_angle_r_moment"])
def test_right_leg_moments_match_opensim(trial, joint):
    result, stats = trial
    assert result.time[0] >= STRIDE[0] and result.time[-1] <= STRIDE[1] and len(result.time) >= 70
    assert stats[joint]["r"] >= 0.99, stats[joint]
    assert stats[joint]["rms_rel"] <= 0.05, stats[joint]
    # reached with the moving knee centre: r >= 0.9998, RMS <= 0.8 % of the peak (hip)
    assert stats[joint]["r"] >= 0.9995, stats[joint]
    assert stats[joint]["rms_rel"] <= 0.015, stats[joint]


@needs_data
@pytest.mark.parametrize("residual", ["pelvis_tx_force", "pelvis_ty_force", "pelvis_tilt_moment"])
def test_pelvis_residuals_match_opensim(trial, residual):
    """With the welded torso corrected by its measured lumbar motion (reached: r 0.983 / 0.994 /
    0.996, RMS 6.0 / 4.6 / 3.2 % of the peak for tx / ty / tilt)."""
    _, stats = trial
    assert stats[residual]["r"] >= 0.97, stats[residual]
    assert stats[residual]["rms_rel"] <= 0.10, stats[residual]


@needs_data
@pytest.mark.slow
def test_third_order_filter_reproduces_opensim_closer():
    """A 3rd-order zero-lag Butterworth at 6 Hz matches OpenSim's ID closer than the 4th-order
    default (reached: hip / knee / ankle RMS 0.21 / 0.08 / 0.006 N m, pelvis residuals r > 0.998)."""
    result = gait7_trial.inverse_dynamics_trial(
        os.path.join(DATA, "subject01_walk_IK.mot"), os.path.join(DATA, "subject01_walk_grf.mot"), OSIM, *STRIDE, order=3
    )
    stats = gait7_trial.compare(result, os.path.join(DATA, "subject01_walk_ID.sto"))
    for col in ("hip_flexion_r_moment", "knee_angle_r_moment", "ankle_angle_r_moment"):
        assert stats[col]["r"] >= 0.9999 and stats[col]["rms_rel"] <= 0.005, (col, stats[col])
    for col in ("pelvis_tx_force", "pelvis_ty_force", "pelvis_tilt_moment"):
        assert stats[col]["r"] >= 0.998 and stats[col]["rms_rel"] <= 0.02, (col, stats[col])


@needs_data
@pytest.mark.slow
def test_fixed_knee_costs_a_few_percent():
    """A revolute knee fixed at its extended-knee centre: r >= 0.996, RMS 1-4 % of the peak."""
    result = gait7_trial.inverse_dynamics_trial(
        os.path.join(DATA, "subject01_walk_IK.mot"), os.path.join(DATA, "subject01_walk_grf.mot"), OSIM, *STRIDE,
        moving_knee=False,
    )  # fmt: skip
    stats = gait7_trial.compare(result, os.path.join(DATA, "subject01_walk_ID.sto"))
    for joint in ("hip_flexion_r_moment", "knee_angle_r_moment", "ankle_angle_r_moment"):
        assert stats[joint]["r"] >= 0.99 and stats[joint]["rms_rel"] <= 0.05, (joint, stats[joint])


@needs_data
def test_trial_writes_opensim_storage(trial, tmp_path):
    result, _ = trial
    sto = result.write(str(tmp_path))
    cols, data, _ = gait7_trial.read_table(sto)
    assert cols == ("time",) + gait7_trial.OUTPUT_COLUMNS
    assert "knee_angle_r_moment" in cols and "pelvis_tx_force" in cols
    np.testing.assert_allclose(data[:, 0], result.time, atol=1e-8)
    np.testing.assert_allclose(data[:, cols.index("ankle_angle_r_moment")], result.moments["ankle_angle_r_moment"], atol=1e-6)
    assert os.path.exists(os.path.join(tmp_path, "gait7_ID.csv"))


OSIM3 = """<?xml version="1.0" encoding="UTF-8"?>
<OpenSimDocument Version="30000">
  <Model name="two">
    <gravity>0 -9.81 0</gravity>
    <BodySet><objects>
      <Body name="ground"><mass>0</mass></Body>
      <Body name="thigh">
        <mass>7.5</mass><mass_center>0 -0.17 0</mass_center>
        <inertia_xx>0.1</inertia_xx><inertia_yy>0.02</inertia_yy><inertia_zz>0.11</inertia_zz>
        <inertia_xy>0</inertia_xy><inertia_xz>0</inertia_xz><inertia_yz>0</inertia_yz>
        <Joint><PinJoint name="hip">
          <parent_body>ground</parent_body>
          <location_in_parent>0.1 0.9 0.05</location_in_parent>
          <orientation_in_parent>0 0 0</orientation_in_parent>
          <location>0 0 0</location><orientation>0 0 0</orientation>
          <CoordinateSet><objects><Coordinate name="hip_flexion"/></objects></CoordinateSet>
        </PinJoint></Joint>
      </Body>
    </objects></BodySet>
  </Model>
</OpenSimDocument>
"""


def test_read_osim_opensim3_layout(tmp_path):
    path = tmp_path / "two.osim"
    path.write_text(OSIM3)
    osim = read_osim(str(path))
    assert list(osim.bodies) == ["thigh"]
    thigh = osim.bodies["thigh"]
    assert (thigh.mass, thigh.izz) == (7.5, 0.11)
    np.testing.assert_allclose(thigh.com, [0.0, -0.17, 0.0])
    hip = osim.joints["hip"]
    assert (hip.parent.body, hip.child.body, hip.coordinates) == ("ground", "thigh", ("hip_flexion",))
    np.testing.assert_allclose(hip.parent.translation, [0.1, 0.9, 0.05])
    np.testing.assert_allclose(osim.gravity, [0.0, -9.81, 0.0])
