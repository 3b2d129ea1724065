"""Small valid sample files for the jaxmbd.datasets tests (imported by the other test_datasets_*
modules), and the helper that finds the offline mirror of real data."""


import pytest

from jaxmbd import datasets as ds

from helpers.paths import SHARED, SHARED_ABSENT

STO = """Coordinates
version=1
nRows=3
nColumns=5
inDegrees=yes

Units are S.I. units (second, meters, Newtons, ...)
endheader
time\tpelvis_tx\tknee_angle_r\thip_flexion_r\tknee_angle_l
      0.00\t0.50\t-10.0\t20.0\t-5.0
      0.01\t0.51\t-20.0\t21.0\t-6.0
      0.02\t0.52\t-30.0\t22.0\t-7.0
"""

STO_OLD = """name walk_ik
datacolumns 3
datarows 2
range 0.0 0.01
endheader
time knee_angle_l ankle_angle_l
0 1 2
0.01 3 4
"""

TRC = (
    "PathFileType\t4\t(X/Y/Z)\twalk.trc\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
    "100.00\t100.00\t3\t2\tmm\t100.00\t1\t3\n"
    "Frame#\tTime\tHeel\t\t\tToe\t\t\n"
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
    "\n"
    "1\t0.00\t100\t200\t300\t400\t500\t600\t\n"
    "2\t0.01\t110\t210\t310\t\t\t\t\n"
    "3\t0.02\t120\t220\t320\t420\t520\t620\t\n"
)

GRF = (
    "walk_grf.mot\t\t\n"
    "version=1\n"
    "nRows=4\n"
    "nColumns=19\n"
    "inDegrees=yes\n"
    "endheader\n"
    "time\tground_force_vx\tground_force_vy\tground_force_vz\tground_force_px\tground_force_py\tground_force_pz\t"
    "1_ground_force_vx\t1_ground_force_vy\t1_ground_force_vz\t1_ground_force_px\t1_ground_force_py\t1_ground_force_pz\t"
    "ground_torque_x\tground_torque_y\tground_torque_z\t1_ground_torque_x\t1_ground_torque_y\t1_ground_torque_z\n"
    + "".join(
        f"{0.01 * i:.2f}\t{i}\t{700 + i}\t{-i}\t0.3\t0\t0.1\t{2 * i}\t{10 * i}\t0\t0.8\t0\t-0.1\t0\t{i}\t0\t0\t0\t{-i}\t\n"
        for i in range(4)
    )
)

GRF_LR = (
    "grf\nnRows=2\nendheader\n"
    "time\tl_ground_force_vx\tl_ground_force_vy\tl_ground_force_vz\tl_ground_force_px\tl_ground_force_py\tl_ground_force_pz\t"
    "r_ground_force_vx\tr_ground_force_vy\tr_ground_force_vz\tr_ground_force_px\tr_ground_force_py\tr_ground_force_pz\n"
    "0\t1\t2\t3\t4\t5\t6\t7\t8\t9\t10\t11\t12\n"
    "1\t1\t2\t3\t4\t5\t6\t7\t8\t9\t10\t11\t12\n"
)

XML = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="30000">
\t<ExternalLoads name="WalkingGRF">
\t\t<objects>
\t\t\t<ExternalForce name="right">
\t\t\t\t<isDisabled>false</isDisabled>
\t\t\t\t<applied_to_body>calcn_r</applied_to_body>
\t\t\t\t<force_expressed_in_body>ground</force_expressed_in_body>
\t\t\t\t<point_expressed_in_body>ground</point_expressed_in_body>
\t\t\t\t<force_identifier>ground_force_v</force_identifier>
\t\t\t\t<point_identifier>ground_force_p</point_identifier>
\t\t\t\t<torque_identifier>ground_torque_</torque_identifier>
\t\t\t</ExternalForce>
\t\t\t<ExternalForce name="left">
\t\t\t\t<applied_to_body>calcn_l</applied_to_body>
\t\t\t\t<force_identifier>1_ground_force_v</force_identifier>
\t\t\t\t<point_identifier>1_ground_force_p</point_identifier>
\t\t\t\t<torque_identifier>1_ground_torque_</torque_identifier>
\t\t\t</ExternalForce>
\t\t</objects>
\t\t<datafile>walk_grf.mot</datafile>
\t</ExternalLoads>
</OpenSimDocument>
"""

CSU = (
    "% TimeStamp\tRHEE.PosX\tRHEE.PosY\tRMT5.PosX\tRMT5.PosY\tFP2.ForX\tFP2.ForY\tFP2.MomZ\n"
    "7.00\t0.60\t0.07\t0.80\t0.04\t-2.0\t 1.0\t0.5\n"
    "7.01\tNaN \tNaN \t0.81\t0.04\t10.0\t400.0\t280.0\n"
    "7.02\t0.62\t0.07\t0.82\t0.04\t20.0\t500.0\t375.0\n"
)

SAMPLES = {"storage": (STO, ".sto"), "trc": (TRC, ".trc"), "grf": (GRF, ".mot"), "csu": (CSU, ".txt"), "xml": (XML, ".xml")}
READERS = {
    "storage": ds.read_storage,
    "trc": ds.read_trc,
    "grf": ds.read_grf,
    "csu": ds.read_csu,
    "xml": ds.read_external_loads,
}


def write(tmp_path, text, suffix=".txt", name="sample"):
    p = tmp_path / f"{name}{suffix}"
    p.write_bytes(text.encode() if isinstance(text, str) else text)
    return p


def real_data(*parts):
    """Path inside the offline mirror ($JAXMBD_DATA_MIRROR or ../shared/datasets), or skip."""
    mirror = ds.mirror_dir(default=SHARED)
    if mirror is None or not mirror.joinpath(*parts).exists():
        pytest.skip(f"{SHARED_ABSENT} (or $JAXMBD_DATA_MIRROR lacks {'/'.join(parts)})")
    return mirror.joinpath(*parts)


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_every_sample_parses(tmp_path, kind):
    text, suffix = SAMPLES[kind]
    assert READERS[kind](write(tmp_path, text, suffix)) is not None
