"""Ground reactions from whole-body kinematics (`jaxmbd.biomech.whole_body`): the centre of mass
against OpenSim's, the momentum balance against subject01's force plates, the kinematic events
against the force-plate events, and the double-support shares in closed form."""

import numpy as np
import pytest
from helpers.oracle import set_coordinates
from helpers.paths import MOCO_2D, SUBJECT01, needs_shared

from jaxmbd.biomech import whole_body
from jaxmbd.biomech.legs import legs
from jaxmbd.biomech.sagittal import SagittalModel
from jaxmbd.datasets import GaitEvents, gait_events, read_osim
from jaxmbd.fitting.problems.foot_contact_data import coordinate_splines, foot_forces

G = 9.80665


@pytest.fixture(scope="module")
def subject01():
    """(SagittalModel, legs, 6 Hz coordinate spline, {side: (time, [fx, fy, px])}) of the walk."""
    if not SUBJECT01.is_dir():
        pytest.skip("the shared subject01 walk is absent")
    sag = SagittalModel(read_osim(SUBJECT01 / "subject01.osim"))
    found = legs(sag)
    spline = coordinate_splines(sag, SUBJECT01 / "subject01_walk_IK.mot", cutoff=whole_body.CUTOFF)
    return sag, found, spline, foot_forces(sag, found, SUBJECT01 / "subject01_walk_grf.mot", spline)


@needs_shared
def test_centre_of_mass_equals_opensim(opensim, subject01):
    sag, _, spline, _ = subject01
    om = opensim.Model(str(SUBJECT01 / "subject01.osim"))
    state = om.initSystem()
    kin = sag.kinematics
    for t in (0.3, 1.0, 1.9):
        c = spline(np.array([t]))[0]
        set_coordinates(om, state, kin.coordinates, c)
        ref = om.calcMassCenterPosition(state)
        np.testing.assert_allclose(whole_body.centre_of_mass(kin, c), [ref.get(i) for i in range(3)], rtol=0, atol=1e-12)


@needs_shared
def test_momentum_balance_matches_the_force_plates(subject01):
    """M (a_com - g) of the 6 Hz IK against the sum of both plates (independent data): vertical
    r 0.978 / 2.8 % BW, AP r 0.981 / 1.9 % BW when written."""
    sag, _, spline, forces = subject01
    t = np.arange(0.05, 2.45, 1 / 200)
    total = whole_body.momentum_ground_reaction(sag.kinematics, spline, t)
    measured = sum(np.column_stack([np.interp(t, tg, f[:, k]) for k in range(2)]) for tg, f in forces.values())
    weight = 72.6 * G
    for k, (r_min, rms_max) in enumerate([(0.97, 0.025), (0.97, 0.035)]):  # AP, vertical
        assert np.corrcoef(total[:, k], measured[:, k])[0, 1] > r_min
        assert np.sqrt(np.mean((total[:, k] - measured[:, k]) ** 2)) < rms_max * weight
    assert np.abs(total[:, 2]).max() < 0.15 * weight  # sideways: small, not zero (3-D motion)


@needs_shared
def test_kinematic_events_match_the_force_plate_events(subject01):
    """Toe-offs within 10 ms of the plates' (20 N); heel strikes 10-40 ms early (the heel is
    furthest forward just before it lands), as Zeni et al. report."""
    sag, found, spline, forces = subject01
    events = whole_body.kinematic_events(sag.kinematics, found, spline, float(spline.x[0]), float(spline.x[-1]))
    for side, (tg, f) in forces.items():
        plate = gait_events(tg, f[:, 1], 20.0)
        ours = events[side]
        assert len(ours.toe_offs) == len(plate.toe_offs) and len(ours.heel_strikes) >= 1
        np.testing.assert_allclose(ours.toe_offs, plate.toe_offs, atol=0.01)
        for hs in ours.heel_strikes:
            lag = plate.heel_strikes[np.argmin(np.abs(plate.heel_strikes - hs))] - hs
            assert 0.01 < lag < 0.04, (side, hs, lag)


def test_support_split_in_closed_form():
    """Right stance to 0.6 s, left from 0.5 s to 1.1 s, right again from 1.3 s: single support
    carries the total; over double support the trailing right foot carries the total at the left
    heel strike falling linearly, the left the rest; flight nothing."""
    events = {"r": GaitEvents(np.array([1.3]), np.array([0.6]), np.nan, 0.1), "l": GaitEvents(np.array([0.5]), np.array([1.1]), np.nan, 0.1)}
    t = np.array([0.2, 0.5, 0.525, 0.55, 0.6, 0.8, 1.2, 1.4])
    total = np.column_stack([np.sin(7 * t), 700 + 100 * np.cos(5 * t)])
    at_strike = np.column_stack([np.sin(7 * 0.5), 700 + 100 * np.cos(5 * 0.5)])
    split = whole_body.support_split(t, events)
    right, left = (split[s].apply(total, np.column_stack([np.sin(7 * split[s].strike), 700 + 100 * np.cos(5 * split[s].strike)])) for s in "rl")
    rest = np.array([0, 1, 0.75, 0.5, 0, 0, 0, 0])[:, None]  # the trailing right foot's part of F(0.5 s)
    single_r, single_l = np.array([1, 0, 0, 0, 0, 0, 0, 1])[:, None], np.array([0, 0, 0, 0, 1, 1, 0, 0])[:, None]
    np.testing.assert_allclose(right, single_r * total + rest * at_strike, atol=1e-12)
    np.testing.assert_allclose(left, single_l * total + (rest > 0) * (total - rest * at_strike), atol=1e-12)
    np.testing.assert_allclose((right + left)[:6], total[:6], atol=1e-12)  # both feet carry the total until the flight


@needs_shared
def test_momentum_balance_of_the_moco_2d_walk():
    """Another model and file generation: Moco's planar 2-D gait model with its half gait cycle of
    OpenSim 4 column labels, against its own ground reactions (a Moco solution, so the two agree
    up to the sampling of the coordinates). Unfiltered (0.47 s is too short for a 6 Hz filter's
    ends): vertical r 0.979 / 5.2 % BW, AP r 0.981 / 1.7 % BW when written."""
    sag = SagittalModel(read_osim(MOCO_2D / "2D_gait.osim"))
    found = legs(sag)
    spline = coordinate_splines(sag, MOCO_2D / "referenceCoordinates.sto", cutoff=0.0)
    t = np.linspace(spline.x[0] + 0.02, spline.x[-1] - 0.02, 200)
    total = whole_body.momentum_ground_reaction(sag.kinematics, spline, t)
    forces = foot_forces(sag, found, MOCO_2D / "referenceGRF.sto", spline)
    measured = sum(np.column_stack([np.interp(t, tg, f[:, k]) for k in range(2)]) for tg, f in forces.values())
    weight = sag.osim.total_mass * G
    for k, (r_min, rms_max) in enumerate([(0.97, 0.03), (0.97, 0.07)]):  # AP, vertical
        assert np.corrcoef(total[:, k], measured[:, k])[0, 1] > r_min
        assert np.sqrt(np.mean((total[:, k] - measured[:, k]) ** 2)) < rms_max * weight


@needs_shared
def test_standing_still_puts_the_centre_of_pressure_under_the_centre_of_mass(subject01):
    """Statics in closed form: with the coordinates held at a walk's frame, the ground reaction
    is M g straight up and its moment about the origin puts the centre of pressure under the
    whole-body centre of mass (M_z / F_y = x_com)."""
    sag, _, spline, _ = subject01
    c0 = spline(np.array([1.0]))[0]
    still = lambda t: np.tile(c0, (np.size(t), 1))
    t = np.linspace(0.0, 0.1, 3)
    force = whole_body.momentum_ground_reaction(sag.kinematics, still, t)
    moment = whole_body.momentum_moment(sag.kinematics, still, t)
    np.testing.assert_allclose(force, np.tile([0.0, 72.6 * G, 0.0], (3, 1)), atol=1e-6)
    com = whole_body.centre_of_mass(sag.kinematics, c0)
    np.testing.assert_allclose(moment[:, 2] / force[:, 1], com[0], atol=1e-9)
    np.testing.assert_allclose(moment[:, 0] / force[:, 1], -com[2], atol=1e-9)  # and under it sideways


@needs_shared
def test_single_support_centre_of_pressure_matches_the_force_plate(subject01):
    """Where one foot is on the ground, M_z / F_y of the 6 Hz IK against the plate's centre of
    pressure (independent data, fy > 20 % BW): 2.0 and 3.6 cm RMS on the left and right single
    supports of the trial when written."""
    sag, found, spline, forces = subject01
    events = whole_body.kinematic_events(sag.kinematics, found, spline, float(spline.x[0]), float(spline.x[-1]), strike_delay=0.026)
    for side, (tg, f) in forces.items():
        t = tg[(tg > 0.1) & (tg < 2.4)][::6]
        split = whole_body.support_split(t, events)
        single = (split[side].own == 1) & (split[side].carried == 0) & (np.interp(t, tg, f[:, 1]) > 0.2 * 72.6 * G)
        cop = whole_body.centres_of_pressure(sag.kinematics, found, spline, t, split)[side]
        error = cop[single] - np.interp(t[single], tg, f[:, 2])
        assert single.sum() > 50 and np.sqrt(np.mean(error**2)) < 0.04, (side, np.sqrt(np.mean(error**2)))


@needs_shared
def test_foot_reactions_add_up_to_the_total(subject01):
    """`foot_reactions` in one call: the two feet carry the whole momentum balance at every
    sample of a walk (no flight), one foot alone in its single support."""
    sag, found, spline, _ = subject01
    t = np.arange(0.2, 2.3, 0.01)
    fr = whole_body.foot_reactions(sag.kinematics, found, spline, t, (float(spline.x[0]), float(spline.x[-1])), strike_delay=0.026)
    np.testing.assert_allclose(fr.force["r"] + fr.force["l"], fr.total, atol=1e-9 * 72.6 * G)
    alone = (fr.split["r"].own == 1) & (fr.split["r"].carried == 0)
    assert alone.sum() > 50 and np.array_equal(fr.force["r"][alone], fr.total[alone]) and not fr.force["l"][alone].any()
