"""Inverse dynamics of a recorded gait trial with the 7-body sagittal model.

`inverse_dynamics_trial` reads OpenSim inverse-kinematics coordinates (.mot, degrees) and ground
reactions (.mot), low-pass filters the coordinates (zero-lag Butterworth, 6 Hz, as OpenSim's ID
tool), builds `jaxmbd.biomech.gait7` with cubic-spline drivers through the filtered coordinates
and the measured ground reactions applied to each foot at the centre of pressure, runs
`jaxmbd.kinematics` over a time window and returns the net joint moments (the relative-angle
driver torques) and the pelvis residuals in OpenSim's names and signs. The knee centre moves with
flexion as in the .osim knee CustomJoint (see `inverse_dynamics_trial`).

Files are read with `jaxmbd.datasets`.
"""

import dataclasses
import math
import os
from typing import Any

import numpy as np

from jaxmbd import PiecewiseLinear, Spline, kinematics
from jaxmbd.datasets import lowpass, read_osim, read_storage
from jaxmbd.files import open_atomic
from jaxmbd.geometry import perpendicular, rotate

from .gait7 import COORDINATES, gait7, pose, segments_from_osim

OUTPUT_COLUMNS = tuple(
    f"{c}_force" if c in ("pelvis_tx", "pelvis_ty") else f"{c}_moment" for c in COORDINATES
)


def read_table(path):
    """An OpenSim .mot/.sto as (columns with "time" first, data (n, 1 + ncol), in_degrees),
    read with `jaxmbd.datasets.read_storage`."""
    storage = read_storage(path)
    return ("time",) + storage.columns, np.column_stack([storage.time, storage.data]), bool(storage.in_degrees)


def write_sto(path, time, columns, data, name="Inverse Dynamics Generalized Forces"):
    """Write an OpenSim storage (.sto) file; `columns` excludes `time`."""
    with open_atomic(path) as fh:
        fh.write(f"{name}\nversion=1\nnRows={len(time)}\nnColumns={len(columns) + 1}\ninDegrees=no\nendheader\n")
        fh.write("\t".join(("time",) + tuple(columns)) + "\n")
        for t, row in zip(time, data):
            fh.write("\t".join(f"{v:.8f}" for v in (t, *row)) + "\n")


def write_csv(path, time, columns, data):
    header = ",".join(("time",) + tuple(columns))
    with open_atomic(path) as fh:
        np.savetxt(fh, np.column_stack([time, data]), delimiter=",", header=header, comments="")


@dataclasses.dataclass
class TrialResult:
    """`time` (n,) s; `moments` dict OpenSim column name -> (n,) N m or N; `solution` the
    `jaxmbd.Solution`; `model` the built model."""

    time: np.ndarray
    moments: dict
    solution: object
    model: object

    def array(self):
        return np.column_stack([self.moments[c] for c in OUTPUT_COLUMNS])

    def write(self, folder, stem="gait7_ID"):
        os.makedirs(folder, exist_ok=True)
        sto = os.path.join(folder, f"{stem}.sto")
        write_sto(sto, self.time, OUTPUT_COLUMNS, self.array())
        write_csv(os.path.join(folder, f"{stem}.csv"), self.time, OUTPUT_COLUMNS, self.array())
        return sto


def _grf_loads(grf_path, knots):
    """Loads per foot from an OpenSim GRF .mot at its own samples (linear interpolation); `knots`
    bounds the time range kept."""
    cols, data, _ = read_table(grf_path)
    keep = (data[:, 0] >= knots[0] - 0.02) & (data[:, 0] <= knots[-1] + 0.02)
    data = data[keep]
    t = data[:, 0]
    idx = {c: i for i, c in enumerate(cols)}
    loads = {}
    for side, prefix in (("r", ""), ("l", "1_")):
        get = lambda name: data[:, idx[prefix + name]]
        load = {k: PiecewiseLinear(t, get(f"ground_force_{c}")) for k, c in (("fx", "vx"), ("fy", "vy"), ("px", "px"), ("py", "py"))}
        tz = get("ground_torque_z")
        if np.any(tz != 0):
            load["tz"] = PiecewiseLinear(t, tz)
        loads[side] = load
    return loads


# Thigh-frame points (m from the hip) from which the moving knee centre is located by two
# distances: one above it (the hip) and one in front of it, so that the two lines cross at right angles.
KNEE_ANCHORS = ((0.0, 0.0), (0.15, -0.454))


def _knee_path(osim, side, theta):
    """Knee centre T (n, 2) in the femur frame and dT/dtheta (n, 2) along knee angles theta (n,)."""
    knee = osim.joints[f"knee_{side}"]
    h = 1e-6
    at = lambda th: np.array([knee.parent.translation[:2] + knee.translation(x)[:2] for x in th])
    return at(theta), (at(theta + h) - at(theta - h)) / (2 * h)


def _torso_correction(osim, knots, filt, lumbar, times, gravity):
    """Change of the pelvis residuals [tx force, ty force, tilt moment] (n, 3) between a torso
    that moves with the measured lumbar_extension and one welded at `lumbar` (what gait7 models):
    the difference of the torso's m (a - g) and of its moment about the pelvis origin."""
    from scipy.interpolate import CubicSpline

    sp = {c: CubicSpline(knots, filt[c], bc_type="not-a-knot") for c in ("pelvis_tx", "pelvis_ty", "pelvis_tilt", "lumbar_extension")}
    d = lambda c, k: sp[c](times, k)
    torso, back = osim.bodies["torso"], osim.joints["back"]
    m, izz = torso.mass, torso.izz
    b = np.asarray(back.parent.translation[:2])
    c = np.asarray(torso.com[:2]) - np.asarray(back.child.translation[:2])
    g = np.asarray(gravity[:2])

    tilt, tilt_d, tilt_dd = d("pelvis_tilt", 0), d("pelvis_tilt", 1), d("pelvis_tilt", 2)
    o_dd = np.stack([d("pelvis_tx", 2), d("pelvis_ty", 2)], axis=-1)
    rb = rotate(tilt, b)
    a_b = tilt_dd[:, None] * perpendicular(rb) - tilt_d[:, None] ** 2 * rb

    def wrench(psi, psi_d, psi_dd):
        rc = rotate(psi, c)
        arm = rb + rc  # torso centre of mass from the pelvis origin
        acc = o_dd + a_b + psi_dd[:, None] * perpendicular(rc) - psi_d[:, None] ** 2 * rc
        f = m * (acc - g)
        return np.column_stack([f, arm[:, 0] * f[:, 1] - arm[:, 1] * f[:, 0] + izz * psi_dd])

    real = wrench(tilt + d("lumbar_extension", 0), tilt_d + d("lumbar_extension", 1), tilt_dd + d("lumbar_extension", 2))
    weld = wrench(tilt + lumbar, tilt_d, tilt_dd)
    return real - weld


def trial_model(ik_path, grf_path, osim_path, *, cutoff=6.0, order=4, lumbar_angle=None, knee_angle=0.0, window=None, margin=0.2, moving_knee=False):
    """The driven gait7 model of a trial and its spline knot times. Returns (model, knots,
    coordinates (n, 9) filtered, SI units, OpenSim signs)."""
    cols, data, in_degrees = read_table(ik_path)
    t = data[:, 0]
    rate = 1.0 / float(np.mean(np.diff(t)))
    idx = {c: i for i, c in enumerate(cols)}
    raw = {}
    for c in COORDINATES + ("lumbar_extension",):
        v = data[:, idx[c]]
        if in_degrees and c not in ("pelvis_tx", "pelvis_ty"):
            v = np.deg2rad(v)
        raw[c] = v
    filt = {c: (lowpass(v, rate, cutoff, order) if cutoff else v) for c, v in raw.items()}
    osim = read_osim(osim_path)
    lumbar = float(np.mean(filt["lumbar_extension"])) if lumbar_angle is None else float(lumbar_angle)
    segments = segments_from_osim(osim, lumbar_angle=lumbar, knee_angle=knee_angle)
    if window is not None:  # spline knots only over the analysed window and a margin
        keep = (t >= window[0] - margin) & (t <= window[1] + margin)
        t = t[keep]
        filt = {c: v[keep] for c, v in filt.items()}
    motion = {c: Spline(t, filt[c]) for c in COORDINATES}
    loads = _grf_loads(grf_path, t)
    q0 = pose(segments, {c: filt[c][0] for c in COORDINATES})
    knee, coupling = None, {}
    if moving_knee:
        knee = {}
        hip = osim.joints["hip_r"].child.translation[:2]
        for side in ("r", "l"):
            path, dpath = _knee_path(osim, side, filt[f"knee_angle_{side}"])
            path = path - hip
            pairs = []
            for tag, a in zip("ab", KNEE_ANCHORS):
                d = path - np.asarray(a)
                length = np.linalg.norm(d, axis=1)
                pairs.append((a, Spline(t, length)))
                # d length / d knee angle, for the knee's generalized force (virtual work)
                coupling[f"knee_{side}_{tag}"] = (t, np.sum(d * dpath, axis=1) / length)
            knee[side] = tuple(pairs)
    model = gait7(segments, motion, loads, q0=q0, gravity=tuple(osim.gravity[:2]), knee_distances=knee)
    extra: dict[str, Any] = dict(coupling=coupling, osim=osim, knots=t, filt=filt, lumbar=lumbar)
    return model, t, np.column_stack([filt[c] for c in COORDINATES]), segments, extra


def inverse_dynamics_trial(ik_path, grf_path, osim_path, t0=0.618, t1=1.853, *, cutoff=6.0, order=4, lumbar_angle=None, knee_angle=0.0, moving_knee=True, moving_torso=True):
    """Net joint moments and pelvis residuals over [t0, t1] at the IK sample times inside it.

    Returns a `TrialResult` with OpenSim's column names (`hip_flexion_r_moment`,
    `knee_angle_r_moment` (+ = extension), `ankle_angle_r_moment` (+ = dorsiflexion), ...,
    `pelvis_tx_force`, `pelvis_ty_force`, `pelvis_tilt_moment`).

    `moving_knee` (default): the knee centre follows the .osim knee CustomJoint's translation
    splines of the knee angle (two distance drivers locate it in the thigh), and the knee moment
    is OpenSim's generalized force of knee_angle, tau + sum_k F_k dl_k/dtheta (virtual work of
    the coupled translation). Otherwise the knee is a revolute fixed at its translation at
    `knee_angle` rad. The torso is welded to the pelvis at `lumbar_angle` (default: the mean
    filtered lumbar_extension); with `moving_torso` (default) the pelvis residuals are corrected
    by the difference of the torso's inertial and gravity wrench between its measured lumbar
    motion and the weld, so that they compare with OpenSim's (whose lumbar joint moves). The leg
    moments do not depend on the torso.

    `order` 4 is the default; on OpenSim's subject01 walk `order=3` reproduces OpenSim's own ID
    result closer (RMS of the leg moments 0.005-0.2 N m against 0.05-0.5 N m), which suggests
    OpenSim's coordinate filter acts like a 3rd-order zero-lag Butterworth."""
    model, knots, coords, segments, extra = trial_model(
        ik_path, grf_path, osim_path, cutoff=cutoff, order=order, lumbar_angle=lumbar_angle, knee_angle=knee_angle,
        window=(t0, t1), moving_knee=moving_knee,
    )  # fmt: skip
    dt = float(np.mean(np.diff(knots)))
    k0 = int(math.ceil((t0 - knots[0]) / dt - 1e-9))
    k1 = int(math.floor((t1 - knots[0]) / dt + 1e-9))
    start, stop = knots[0] + k0 * dt, knots[0] + k1 * dt
    q_guess = pose(segments, dict(zip(COORDINATES, coords[k0])))
    sol = kinematics(model, stop, dt, t0=start, q_guess=q_guess)
    names = list(sol.driver_names)
    drv = np.asarray(sol.driver_reactions)
    moments = {}
    for c, col in zip(COORDINATES, OUTPUT_COLUMNS):
        moments[col] = drv[:, names.index(c)]
    if moving_torso:
        corr = _torso_correction(extra["osim"], extra["knots"], extra["filt"], extra["lumbar"], np.asarray(sol.t), extra["osim"].gravity)
        for k, col in enumerate(("pelvis_tx_force", "pelvis_ty_force", "pelvis_tilt_moment")):
            moments[col] = moments[col] + corr[:, k]
    for name, (tk, dl) in extra["coupling"].items():  # moving knee: Q = tau + sum_k F_k d l_k / d theta
        side = name.split("_")[1]
        moments[f"knee_angle_{side}_moment"] = moments[f"knee_angle_{side}_moment"] + drv[:, names.index(name)] * np.interp(sol.t, tk, dl)
    return TrialResult(np.asarray(sol.t), moments, sol, model)


def compare(result, reference_sto, columns=None):
    """Pearson r and RMS difference (absolute and as a fraction of the reference's peak
    magnitude) per column against an OpenSim ID .sto, at the nearest reference times."""
    cols, data, _ = read_table(reference_sto)
    idx = {c: i for i, c in enumerate(cols)}
    rows = np.asarray([int(np.argmin(np.abs(data[:, 0] - t))) for t in result.time])
    out = {}
    for col in columns or OUTPUT_COLUMNS:
        ref = data[rows, idx[col]]
        ours = np.asarray(result.moments[col])
        rms = float(np.sqrt(np.mean((ours - ref) ** 2)))
        out[col] = {"r": float(np.corrcoef(ours, ref)[0, 1]), "rms": rms, "rms_rel": rms / float(np.max(np.abs(ref)))}
    return out
