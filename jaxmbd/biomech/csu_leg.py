"""Planar leg inverse dynamics of a Cleveland State (CSU) gait trial with the jaxmbd engine.

The trial format is that of `jaxmbd.datasets.read_csu` (markers RSHO, RGTRO, RLEK, RLM, RHEE,
RMT5 in m, one force plate Fx, Fy N and Mz N m about the global origin, x forward, y up). The
analysis follows the Winter-style 2-D inverse dynamics of the lab's `leg2d.m`
(GaitAnalysisToolKit 0.2.0), re-implemented here:

* Filter: each marker (its valid samples only) and the force plate channels pass a dual-pass
  second-order low-pass Butterworth (cut-off `cutoff` / 0.802 per pass, Winter's correction)
  integrated per sample with the trapezoidal rule, which also yields the first derivative (its
  state) and the second (difference of the first); missing marker samples are then filled by
  linear interpolation of the filtered signals and derivatives. As in the reference the forward
  pass starts from the backward pass's final state (see `jaxmbd.datasets.winter_filtfilt`).
* Segments from the filtered markers: thigh RGTRO -> RLEK (hip at RGTRO), shank RLEK -> RLM
  (knee at RLEK), foot RHEE -> RMT5 (ankle at RLM; the heel-toe line is the foot axis); HAT
  RSHO -> RGTRO only for the hip angle. Winter's fractions of body mass `mass` (default 67.2 kg),
  centre of mass along the axis from the proximal marker and radius of gyration about it:
  thigh 0.100 / 0.433 / 0.323, shank 0.0465 / 0.433 / 0.302, foot 0.0145 / 0.5 / 0.475, lengths
  the mean marker distances.

Multibody formulation (zero degrees of freedom, 9 coordinates): three bodies thigh, shank, foot,
each with its x axis along its proximal -> distal marker line (so phi is the marker line's
angle), centre of mass at its fraction of the mean marker distance from the proximal marker;
drivers: hip point x and y (the RGTRO trajectory), thigh angle, and the relative angles knee =
phi_shank - phi_thigh and ankle = phi_foot - phi_shank; and two joints, at the knee (the shank's
proximal end on the thigh axis) and the ankle (the malleolus point of the foot, fixed in the foot
frame at its mean marker position relative to the heel-toe line, on the shank axis). With
`segments="markers"` (default) each of these joints is a point-offset driver that keeps the
joint on the proximal segment's axis at the filtered marker distance (RGTRO-RLEK for the knee,
RLEK-RLM for the ankle), as the reference places its joints at the markers in every frame (skin
markers do not keep their distances: +-1 to 2 cm); with `segments="rigid"` they are revolute
joints at the mean distances. The
driver functions return the filter's value, first and second derivative at its samples (linear
between them), so `jaxmbd.kinematics` at the sample times sees exactly the filtered kinematics;
`motion="spline"` uses cubic splines through the filtered values instead. The ground reaction
(filtered Fx, Fy) acts on the foot at the centre of pressure (Mz / Fy on the plate surface y = 0,
where |Fy| > `cop_threshold` N, with the rest of Mz as a free moment so that the load's moment about
the origin is exactly Mz), `applied_load(..., point_frame="global")`, gravity 9.81 m/s^2.

Then the driver reactions are the net joint loads, as in Winter's proximal recursion: the hip
point drivers' forces and the thigh angle driver's torque are the force and moment that the
pelvis applies to the thigh at the hip; the knee and ankle relative-angle driver torques are the
net moments at those joints; the reactions of the knee and ankle joints (point-offset drivers or
revolutes) on the shank and on the foot the knee and ankle forces. Signs as the reference: hip flexion, knee flexion and ankle plantarflexion positive
(hip angle = phi_thigh - phi_HAT, knee = -(phi_shank - phi_thigh), ankle = -(phi_foot -
phi_shank), the moments likewise), forces on the distal segment in the global frame; moments in
N m/kg and forces in N/kg (divided by `mass`). The rigid segments differ from the reference's
marker-defined ones only where the reference's centre of mass moves with the marker distances
(and, with `segments="rigid"`, by the joint positions).
"""

import dataclasses
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from jaxmbd import AbstractFunction, ModelBuilder, PiecewiseLinear, Spline, kinematics
from jaxmbd.datasets import DataFormatError, load_default, read_csu, winter_filtfilt
from jaxmbd.files import open_atomic
from jaxmbd.geometry import rotate

from .checks import check_finite_output

MARKERS = ("RSHO", "RGTRO", "RLEK", "RLM", "RHEE", "RMT5")
# name: (proximal marker, distal marker, joint marker, mass fraction, com fraction, gyration fraction)
SEGMENTS = {
    "thigh": ("RGTRO", "RLEK", "RGTRO", 0.100, 0.433, 0.323),
    "shank": ("RLEK", "RLM", "RLEK", 0.0465, 0.433, 0.302),
    "foot": ("RHEE", "RMT5", "RLM", 0.0145, 0.5, 0.475),
}
WINTER = {name: v[3:] for name, v in SEGMENTS.items()}
# What the regression output refresults_leg2d.tsv (GaitAnalysisToolKit's refresults.mat) was made
# with, found by fitting it: a 4 Hz cut-off (not the 6 Hz of its test script) and the foot's mass
# fraction 0.0145 and gyration fraction 0.475 for every segment (the centre of mass fractions are
# Winter's). With these the filtered angles and velocities agree to 1e-8.
REFERENCE_FRACTIONS = {"thigh": (0.0145, 0.433, 0.475), "shank": (0.0145, 0.433, 0.475), "foot": (0.0145, 0.5, 0.475)}
REFERENCE_CUTOFF = 4.0
JOINTS = ("hip", "knee", "ankle")
GRAVITY = 9.81
#: Body mass (kg) of the embedded trial's subject, the default of every CSU trial.
MASS = 67.2
# Column names of the reference (refresults_leg2d.tsv) and of `CSUResult.write_csv`.
COLUMNS = (
    "hip_angle_rad", "knee_angle_rad", "ankle_angle_rad",
    "hip_vel_rad_s", "knee_vel_rad_s", "ankle_vel_rad_s",
    "hip_moment_Nm_per_kg", "knee_moment_Nm_per_kg", "ankle_moment_Nm_per_kg",
    "hip_Fx_N_per_kg", "hip_Fy_N_per_kg", "knee_Fx_N_per_kg", "knee_Fy_N_per_kg", "ankle_Fx_N_per_kg", "ankle_Fy_N_per_kg",
)  # fmt: skip


# ---------------------------------------------------------------------------------------------
# filter


def filter_markers(time, markers, cutoff=6.0, carry_state=True, names=None, source=None):
    """Filtered markers and derivatives, each (n, m, 2): every marker's valid (non-NaN) samples
    are filtered (`winter_filtfilt`, uneven steps across gaps), then resampled to `time` linearly.
    `names` and `source` name a marker with fewer than two valid samples in the error."""
    n, m, _ = markers.shape
    out = np.zeros((3, n, m, 2))
    for j in range(m):
        ok = ~np.isnan(markers[:, j]).any(axis=1)
        if ok.sum() < 2:
            name = names[j] if names else f"marker {j}"
            raise DataFormatError(source, None, f"{name}.PosX", f"{int(ok.sum())} valid sample(s) of {name}; the filter needs two or more")
        for k, v in enumerate(winter_filtfilt(time[ok], markers[ok, j], cutoff, carry_state=carry_state)):
            out[k, :, j] = np.column_stack([np.interp(time, time[ok], v[:, c]) for c in range(2)])
    return out


# ---------------------------------------------------------------------------------------------
# kinematics of the marker-defined segments


def _line_angle(p, pd, pdd, d, dd, ddd):
    """Angle of the line p -> d (n,) unwrapped, and its first and second time derivatives."""
    rx, ry = d[:, 0] - p[:, 0], d[:, 1] - p[:, 1]
    rxd, ryd = dd[:, 0] - pd[:, 0], dd[:, 1] - pd[:, 1]
    rxdd, rydd = ddd[:, 0] - pdd[:, 0], ddd[:, 1] - pdd[:, 1]
    r2 = rx**2 + ry**2
    w = (rx * ryd - ry * rxd) / r2
    wd = (rx * rydd - ry * rxdd) / r2 - 2 * (rx * ryd - ry * rxd) * (rx * rxd + ry * ryd) / r2**2
    return np.unwrap(np.arctan2(ry, rx)), w, wd


@dataclasses.dataclass
class LegKinematics:
    """Filtered trial: `time` (n,); `markers`, `markers_d`, `markers_dd` (n, 6, 2) by `MARKERS`;
    `angle`, `rate`, `accel` dicts segment ("hat", "thigh", "shank", "foot") -> (n,) of the
    marker line's angle; `length` dict segment -> mean marker distance m; `length_t`
    dict segment -> (distance (n,), its rate, its second derivative); `ankle_in_foot` (2,)
    the malleolus relative to the heel marker in the foot frame (mean); `grf` (n, 3)
    filtered [Fx N, Fy N, Mz N m]."""

    time: np.ndarray
    markers: np.ndarray
    markers_d: np.ndarray
    markers_dd: np.ndarray
    angle: dict
    rate: dict
    accel: dict
    length: dict
    length_t: dict
    ankle_in_foot: np.ndarray
    grf: np.ndarray

    def marker(self, name, derivative=0):
        return (self.markers, self.markers_d, self.markers_dd)[derivative][:, MARKERS.index(name)]


def leg_kinematics(trial, cutoff=6.0, carry_state=True):
    """`LegKinematics` of a `jaxmbd.datasets.PlanarGaitTrial` (markers `MARKERS` needed)."""
    missing = [m for m in MARKERS if m not in trial.marker_names]
    if missing:
        raise DataFormatError(trial.source, None, f"{missing[0]}.PosX", f"markers {missing} missing; the CSU leg model "
                              f"needs {list(MARKERS)} and the file has {list(trial.marker_names)}")  # fmt: skip
    time = np.asarray(trial.time, float)
    raw = np.stack([trial.marker(m) for m in MARKERS], axis=1)
    f, fd, fdd = filter_markers(time, raw, cutoff, carry_state, MARKERS, trial.source)
    kin = LegKinematics(time, f, fd, fdd, {}, {}, {}, {}, {}, np.zeros(2), np.zeros((len(time), 3)))
    lines = dict(hat=("RSHO", "RGTRO"), **{k: v[:2] for k, v in SEGMENTS.items()})
    for seg, (p, d) in lines.items():
        kin.angle[seg], kin.rate[seg], kin.accel[seg] = _line_angle(*(kin.marker(p, k) for k in range(3)), *(kin.marker(d, k) for k in range(3)))
        kin.length[seg] = float(np.mean(np.linalg.norm(kin.marker(d) - kin.marker(p), axis=1)))
        r, rd, rdd = (kin.marker(d, k) - kin.marker(p, k) for k in range(3))
        ln = np.linalg.norm(r, axis=1)
        rrd = np.sum(r * rd, axis=1)
        kin.length_t[seg] = (ln, rrd / ln, (np.sum(rd * rd + r * rdd, axis=1)) / ln - rrd**2 / ln**3)
    kin.ankle_in_foot = np.mean(rotate(-kin.angle["foot"], kin.marker("RLM") - kin.marker("RHEE")), axis=0)
    load = np.column_stack([trial.force, trial.moment])
    kin.grf = winter_filtfilt(time, load, cutoff, carry_state=carry_state)[0]
    return kin


# ---------------------------------------------------------------------------------------------
# the driven multibody leg


class SampledMotion(AbstractFunction):
    """A driver function from samples of a motion and of its first and second derivatives
    (t, f, fd, fdd), each linearly interpolated: exact at the samples (where the analysis runs)."""

    t: jax.Array
    f: jax.Array
    fd: jax.Array
    fdd: jax.Array

    def __init__(self, t, f, fd, fdd):
        self.t, self.f, self.fd, self.fdd = (jnp.asarray(v, dtype=float) for v in (t, f, fd, fdd))

    def __call__(self, t):
        at = lambda v: jnp.interp(t, self.t, v)
        if self.f.ndim == 2:  # stacked by the model builder
            at = jax.vmap(lambda tk, v: jnp.interp(t, tk, v))
            return at(self.t, self.f), at(self.t, self.fd), at(self.t, self.fdd)
        return at(self.f), at(self.fd), at(self.fdd)


def _check_fractions(fractions):
    fractions = dict(WINTER if fractions is None else fractions)
    for name in SEGMENTS:
        v = fractions.get(name)
        if v is None or len(v) != 3 or not all(float(x) > 0 for x in v):
            raise ValueError(f"fractions[{name!r}] must be (mass, com, gyration) fractions > 0, got {v!r}")
    return fractions


def leg_model(kin, mass=MASS, motion="filter", cop_threshold=20.0, fractions=None, segments="markers"):
    """The driven 3-body leg (see the module docstring) of `LegKinematics` `kin`: a `Model`
    with bodies thigh, shank, foot; `knee`, `ankle` (point-offset drivers, or revolute joints with
    `segments="rigid"`); drivers `hip_x`, `hip_y`, `thigh_angle`, `knee_angle`, `ankle_angle`;
    load `grf`. `segments` "markers" or "rigid"
    (see the module docstring). `fractions`: segment -> (mass,
    centre of mass, radius of gyration) fractions, default `WINTER`."""
    fr_ = _check_fractions(fractions)
    _segment = lambda name: (fr_[name][0] * mass, fr_[name][1], fr_[name][2])
    if not mass > 0:
        raise ValueError(f"body mass must be positive, got {mass}")
    if segments not in ("rigid", "markers"):
        raise ValueError(f"segments must be 'rigid' or 'markers', got {segments!r}")
    if motion not in ("filter", "spline"):
        raise ValueError(f"motion must be 'filter' or 'spline', got {motion!r}")
    t = kin.time
    lt, ls = kin.length["thigh"], kin.length["shank"]
    a_f = kin.ankle_in_foot - np.array([fr_["foot"][1] * kin.length["foot"], 0.0])  # from the foot's centre of mass

    def fn(f, fd, fdd):
        return SampledMotion(t, f, fd, fdd) if motion == "filter" else Spline(t, f)

    hip = kin.marker("RGTRO"), kin.marker("RGTRO", 1), kin.marker("RGTRO", 2)
    ang = {s: (kin.angle[s], kin.rate[s], kin.accel[s]) for s in ("thigh", "shank", "foot")}
    rel = lambda a, b: tuple(x - y for x, y in zip(ang[a], ang[b]))

    # initial guess: the rigid chain at the first sample
    pt, ps, pf = (kin.angle[s][0] for s in ("thigh", "shank", "foot"))
    h0 = kin.marker("RGTRO")[0]
    e = lambda p: np.array([math.cos(p), math.sin(p)])
    ct = _segment("thigh")[1]
    cs = _segment("shank")[1]
    knee0 = h0 + lt * e(pt)
    ankle0 = knee0 + ls * e(ps)
    foot0 = ankle0 - rotate(pf, a_f)

    mb = ModelBuilder(gravity=(0.0, -GRAVITY))
    for name, com, phi, length in (("thigh", h0 + ct * lt * e(pt), pt, lt), ("shank", knee0 + cs * ls * e(ps), ps, ls), ("foot", foot0, pf, kin.length["foot"])):
        m, _, fr = _segment(name)
        mb.body(name, m, m * (fr * length) ** 2, (*com, phi))
    if segments == "rigid":
        mb.revolute(("thigh", "shank"), (((1 - ct) * lt, 0.0), (-cs * ls, 0.0)), name="knee")
        mb.revolute(("shank", "foot"), (((1 - cs) * ls, 0.0), tuple(a_f)), name="ankle")
    else:  # the distal joint slides along the segment axis with the marker distance
        for (a, b), pa, pb, seg in ((("thigh", "shank"), (-ct * lt, 0.0), (-cs * ls, 0.0), "thigh"), (("shank", "foot"), (-cs * ls, 0.0), tuple(a_f), "shank")):
            mb.point_offset_driver((a, b), (pa, pb), (1.0, 0.0), fn(*kin.length_t[seg]), name={"thigh": "knee", "shank": "ankle"}[seg])
    hip_point = (-ct * lt, 0.0)
    mb.coordinate_driver("thigh", "x", fn(*(v[:, 0] for v in hip)), point=hip_point, name="hip_x")
    mb.coordinate_driver("thigh", "y", fn(*(v[:, 1] for v in hip)), point=hip_point, name="hip_y")
    mb.angle_driver("thigh", fn(*ang["thigh"]), name="thigh_angle")
    mb.relative_angle_driver(("shank", "thigh"), fn(*rel("shank", "thigh")), name="knee_angle")
    mb.relative_angle_driver(("foot", "shank"), fn(*rel("foot", "shank")), name="ankle_angle")
    fx, fy, mz = kin.grf.T
    stance = np.abs(fy) > cop_threshold
    px = np.where(stance, mz / np.where(stance, fy, 1.0), 0.0)
    load = dict(fx=fx, fy=fy, px=px, py=np.zeros_like(px), tz=mz - px * fy)
    mb.applied_load("foot", point_frame="global", name="grf", **{k: PiecewiseLinear(t, v) for k, v in load.items()})
    return mb.build()


@dataclasses.dataclass
class CSUResult:
    """`time` (n,) s; `angles`, `velocities`, `moments` (n, 3) hip, knee, ankle (rad, rad/s,
    N m/kg); `forces` (n, 6) [hip Fx, Fy, knee Fx, Fy, ankle Fx, Fy] N/kg on the distal segment;
    `mass` kg; `solution` the `jaxmbd.Solution`, `model` the `Model`, `kinematics` the
    `LegKinematics`."""

    time: np.ndarray
    angles: np.ndarray
    velocities: np.ndarray
    moments: np.ndarray
    forces: np.ndarray
    mass: float
    solution: object
    model: object
    kinematics: object

    def table(self):
        """(n, 15) in `COLUMNS` order."""
        return np.column_stack([self.angles, self.velocities, self.moments, self.forces])

    def columns(self) -> dict[str, np.ndarray]:
        """Dict column name -> (n,)."""
        return dict(zip(COLUMNS, self.table().T))

    def write_csv(self, path):
        """CSV with header `time_s` and `COLUMNS` (units in the names)."""
        header = ",".join(("time_s",) + COLUMNS)
        check_finite_output(path, COLUMNS, self.table())
        with open_atomic(path) as fh:
            np.savetxt(fh, np.column_stack([self.time, self.table()]), delimiter=",", header=header, comments="", fmt="%.10g")
        return path


def load_trial(path=None):
    """A CSU trial: `read_csu(path)`, or the embedded default trial when `path` is None."""
    return load_default() if path is None else read_csu(path)


def inverse_dynamics_csu(trial=None, mass=MASS, *, cutoff=6.0, fractions=None, segments="markers", motion="filter", carry_state=True, cop_threshold=20.0):
    """Net joint moments and forces of a CSU trial (`PlanarGaitTrial`, a path, or None for the
    embedded default trial) over all its samples with the driven leg model; a `CSUResult`.

    `cutoff` Hz and `fractions` (default `WINTER`) as documented for leg2d; the lab's regression
    file refresults_leg2d.tsv was made with `cutoff=REFERENCE_CUTOFF`,
    `fractions=REFERENCE_FRACTIONS` (see there)."""
    if trial is None or isinstance(trial, (str, pathlib.Path)):
        trial = load_trial(trial)
    kin = leg_kinematics(trial, cutoff, carry_state)
    model = leg_model(kin, mass, motion, cop_threshold, fractions, segments)
    t = kin.time
    dt = float(np.mean(np.diff(t)))
    if np.max(np.abs(np.diff(t) - dt)) > 1e-6 * dt:
        raise ValueError(f"{trial.source}: time steps are not uniform")
    sol = kinematics(model, float(t[0] + dt * (len(t) - 1)), dt, t0=float(t[0]), q_guess=model.q0)
    names = list(sol.driver_names)
    drv = np.asarray(sol.driver_reactions)
    react = np.asarray(sol.reactions)
    rnames = list(sol.reaction_names)
    moments = np.column_stack([drv[:, names.index("thigh_angle")], -drv[:, names.index("knee_angle")], -drv[:, names.index("ankle_angle")]]) / mass
    forces = np.column_stack(
        [drv[:, names.index("hip_x")], drv[:, names.index("hip_y")], react[:, rnames.index("knee"), 1, :2], react[:, rnames.index("ankle"), 1, :2]]
    ) / mass  # fmt: skip
    a, r = kin.angle, kin.rate
    angles = np.column_stack([a["thigh"] - a["hat"], -(a["shank"] - a["thigh"]), -(a["foot"] - a["shank"])])
    velocities = np.column_stack([r["thigh"] - r["hat"], -(r["shank"] - r["thigh"]), -(r["foot"] - r["shank"])])
    return CSUResult(np.asarray(sol.t), angles, velocities, moments, forces, float(mass), sol, model, kin)


# ---------------------------------------------------------------------------------------------
# reference


def read_reference(path):
    """A leg2d result table (tab-separated, header `time` and `COLUMNS`): (time (n,), dict)."""
    with open(path) as fh:
        header = fh.readline().split()
    data = np.loadtxt(path, skiprows=1, ndmin=2)
    cols = {c: data[:, k] for k, c in enumerate(header)}
    missing = [c for c in ("time",) + COLUMNS if c not in cols]
    if missing:
        raise ValueError(f"{path}: columns {missing} missing")
    return cols.pop("time"), cols


def compare_reference(result, path, columns=COLUMNS):
    """Pearson r and RMS difference per column against a leg2d reference table at the nearest
    reference times: dict column -> {"r", "rms", "rms_rel" (RMS / peak |reference|)}."""
    t_ref, ref = read_reference(path)
    rows = np.asarray([int(np.argmin(np.abs(t_ref - t))) for t in result.time])
    ours = result.columns()
    out = {}
    for c in columns:
        a, b = np.asarray(ours[c]), ref[c][rows]
        rms = float(np.sqrt(np.mean((a - b) ** 2)))
        out[c] = {"r": float(np.corrcoef(a, b)[0, 1]), "rms": rms, "rms_rel": rms / float(np.max(np.abs(b)))}
    return out
