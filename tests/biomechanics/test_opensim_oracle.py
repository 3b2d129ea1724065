"""OpenSim 4.6 as the oracle: for every shared OpenSim model (2.x, 3.x and 4.x XML), OpenSim's
InverseDynamicsTool and jaxmbd on the same synthetic sagittal motion and ground reactions.

Hip, knee, ankle, pelvis and lumbar columns agree within r >= 0.999 and RMS <= 1 % of peak;
the columns of joints whose axis is tilted out of the plane have the measured deviation bounds of
`DEVIATION` (docs/datasets.md). Skipped without the `opensim` package (pip install
'jaxmbd[opensim]'; .ci/run installs it) or without the shared models.
"""

import os
import warnings

import numpy as np
import pytest
from helpers.opensim_cases import MODELS, without_component_forces, write_trial
from helpers.oracle import opensim_or_skip
from helpers.paths import MOCO_2D, needs_shared

from jaxmbd.biomech import opensim_inverse_dynamics
from jaxmbd.datasets import read_storage

osim = opensim_or_skip()

CASES = [
    "gait10dof18musc.osim", "gait10dof18musc_subject01_v30000.osim", "leg6dof9musc.osim", "leg6dof9musc_v20303.osim",
    "BothLegs_v20303.osim", "gait2354_simbody.osim", "Rajagopal2016.osim", "FullBodyModel_Hamner2010_v2_0.osim",
]  # fmt: skip
#: (model, column) -> (RMS bound as a fraction of peak, least r) for joints whose axes leave the
#: plane: the Walker knee couples tibial rotation to flexion (17 deg from the plane's normal),
#: the leg6dof9musc ankle is tilted 16 deg. Measured: 1.07 % (r 0.99994), 1.03 % (r 0.99982).
#: The arms (elbows and wrists tilted 13 deg, forearm pronation out of the plane) get 4 % and
#: r 0.95: measured 0.5-3.4 %, r down to 0.967 (Hamner's right elbow).
DEVIATION = {
    ("Rajagopal2016.osim", "knee_angle_r_moment"): (0.015, 0.999), ("leg6dof9musc.osim", "ankle_angle_r_moment"): (0.015, 0.999),
    ("leg6dof9musc_v20303.osim", "ankle_angle_r_moment"): (0.015, 0.999),
}  # fmt: skip
ARMS = ("arm_", "elbow_", "wrist_")
pytestmark = needs_shared


def _opensim_id(setup):
    folder = os.path.dirname(setup)
    assert osim.InverseDynamicsTool(setup).run()
    return os.path.join(folder, "opensim_id.sto")


def _compare(result, reference, model):
    ref = read_storage(reference)
    assert np.allclose(ref.time, result.time)
    for k, column in enumerate(result.columns):
        ours, theirs = result.values[:, k], np.asarray(ref.column(column))
        peak = np.max(np.abs(theirs))
        if peak < 1e-6:  # a massless, unloaded body (BothLegs' patellae): zero in both
            assert np.max(np.abs(ours)) < 1e-5, column
            continue
        rms = np.sqrt(np.mean((ours - theirs) ** 2)) / peak
        r = np.corrcoef(ours, theirs)[0, 1]
        bound, least_r = DEVIATION.get((model, column), (0.01, 0.999))
        if column.startswith(ARMS):
            bound, least_r = 0.04, 0.95
        assert r >= least_r and rms <= bound, f"{model} {column}: r {r:.5f}, RMS {100 * rms:.3f} % of peak"


@pytest.mark.parametrize("model", CASES)
def test_sagittal_moments_match_opensim(tmp_path, model):
    setup = write_trial(os.path.join(MODELS, model), str(tmp_path))
    reference = _opensim_id(setup)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = opensim_inverse_dynamics(setup=setup)
    _compare(result, reference, model)


def test_loads_expressed_in_the_foot_frame(tmp_path):
    """ExternalForces whose force, point and torque are given in the calcaneus frame."""
    setup = write_trial(os.path.join(MODELS, "gait2354_simbody.osim"), str(tmp_path), frame="foot")
    reference = _opensim_id(setup)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = opensim_inverse_dynamics(setup=setup)
    _compare(result, reference, "gait2354_simbody.osim")


def test_filtered_degrees_as_opensim(tmp_path):
    """Coordinates in degrees with OpenSim's 6 Hz filter: padding, IIR and quintic spline alike."""
    setup = write_trial(os.path.join(MODELS, "leg6dof9musc_v20303.osim"), str(tmp_path), cutoff=6.0, in_degrees=True)
    reference = _opensim_id(setup)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = opensim_inverse_dynamics(setup=setup)
    _compare(result, reference, "leg6dof9musc_v20303.osim")


def test_component_forces_are_reported_and_the_rest_matches(tmp_path):
    """OpenSim applies the contact spheres and muscles among 2D_gait's <components> whatever the
    setup excludes; jaxmbd says so, and matches OpenSim once they are removed."""
    model = str(MOCO_2D / "2D_gait.osim")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = opensim_inverse_dynamics(setup=write_trial(model, str(tmp_path)))
    assert any("SmoothSphereHalfSpaceForce" in w for w in result.warnings)
    stripped = tmp_path / "stripped"
    stripped.mkdir()
    setup = write_trial(without_component_forces(model, str(stripped)), str(stripped))
    reference = _opensim_id(setup)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = opensim_inverse_dynamics(setup=setup)
    assert result.report["forces_opensim_would_include"] == []
    _compare(result, reference, "2D_gait.osim")
