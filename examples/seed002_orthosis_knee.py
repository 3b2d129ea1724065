"""Seed 002: healthy knee (cruciate four-bar, patella, quadriceps) and injured knee in the active
orthosis, driven by the measured knee angle of one real stride; sit-to-stand orthosis loads.

    python examples/seed002_orthosis_knee.py [--out out/seed002_orthosis_knee] [--mass 70]

Stride: the embedded Cleveland State trial (jaxmbd.datasets.load_default, right leg, 100 Hz),
heel strike to heel strike (vertical force above 20 N); knee flexion = angle of the thigh
marker line (RGTRO-RLEK) minus that of the shank line (RLEK-RLM), markers low-pass filtered at
6 Hz (4th-order zero-lag Butterworth, missing samples interpolated first); it keeps the markers'
offset of about 10 deg at heel strike. The femur is the fixed base as in the paper, so
the thigh's own motion is left out. Both models are driven through splines at the samples: the
healthy knee by its quadriceps length, the orthosis by its ball-screw length, each the closed-form
value for the measured flexion, so that both realise that flexion at every sample.

Printed (JSON) and plotted: quadriceps tension and ball-screw force by inverse dynamics (no
ground reaction acts and gravity extends the hanging shank, so the tension is mostly negative: a
flexor, not the quadriceps, would be needed; the screw force is positive when it pushes the stock
away from the motor), the
instant-centre path (tibiofemoral rolling), the deviation of the orthosis knee's motion from the
healthy knee's (`orthosis_knee.motion_deviation`: largest ankle-position difference over the
ankle's excursion in the stride; the paper reports at most 15 %), and the sit-to-stand torque and
ball-screw force of section 5.2. Values the paper leaves out (attachment points, orthosis sizes
and masses, the legs' share of body mass 2 x 0.161 after Winter, seated flexion 90 deg) are
parameters of `KneeGeometry`, `OrthosisGeometry` and `sit_to_stand`.
"""

import argparse
import json
import math
import os

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import jaxmbd
from jaxmbd import datasets
from jaxmbd.models import orthosis_knee as ok

HERE = os.path.dirname(os.path.abspath(__file__))
LEG_FRACTION = 2 * (0.100 + 0.0465 + 0.0145)  # both legs' share of body mass (Winter)


def stride_knee_angle(trial=None, cutoff=6.0):
    """(t (n,) s from 0, flexion (n,) rad) of the first full right stride of a CSU trial."""
    return datasets.stride_knee_flexion(datasets.load_default() if trial is None else trial, cutoff)


def stride_models(t, theta, knee=ok.KNEE, orthosis=ok.ORTHOSIS):
    """Healthy knee driven by its quadriceps length and orthosis knee by its screw length, both
    splines through the closed-form values for flexion theta (n,) at the sample times t (n,)."""
    quad = jaxmbd.Spline(t, ok.quadriceps_length(knee, theta))
    screw = jaxmbd.Spline(t, ok.screw_length(orthosis, theta)[0])
    healthy = ok.healthy_knee(knee, flexion=float(theta[0]), quadriceps_length=quad)
    orth = ok.orthosis_knee(knee, orthosis, flexion=float(theta[0]), screw=screw)
    return healthy, orth


def sit_to_stand(body_mass=70.0, leg_fraction=LEG_FRACTION, cog_distance=0.2, flexion=math.pi / 2, knee=ok.KNEE, orthosis=ok.ORTHOSIS, gravity=9.81):
    """Section 5.2 by inverse dynamics. Seated model: shank fixed, the load (half the body mass
    less the legs) hinged at the knee with its centre of gravity `cog_distance` m behind the knee
    axis; the knee driver's torque is the torque to stand up. That torque, flexing, loads the
    static orthosis model (gravity off) at `flexion`; its ball-screw driver gives the screw force
    (N, negative: the screw pulls the stock towards the motor)."""
    load = 0.5 * body_mass * (1.0 - leg_fraction)
    seated = (
        jaxmbd.ModelBuilder(gravity=(0.0, -gravity))
        .body("upper", load, 1.0, (-cog_distance, 0.0, 0.0))
        .revolute(("ground", "upper"), ((0.0, 0.0), (cog_distance, 0.0)), name="knee")
        .angle_driver("upper", 0.0, name="knee_angle")
        .build()
    )
    torque = -float(_static(seated)["driver_reactions"][0, 0])
    screw = jaxmbd.Constant(float(ok.screw_length(orthosis, flexion)[0]))
    mb = ok.orthosis_knee_builder(knee, orthosis, flexion=flexion, screw=screw, gravity=0.0)
    model = mb.applied_load("tibia", tz=jaxmbd.Constant(-torque), name="seated_load").build()
    screw_force = float(_static(model)["driver_reactions"][0, 0])
    return {"load_mass_kg": load, "knee_torque_Nm": torque, "screw_force_N": screw_force, "flexion_deg": math.degrees(flexion)}


def _static(model):
    z = jax.numpy.zeros_like(model.q0)[None]
    return jaxmbd.inverse_dynamics(model, jax.numpy.zeros(1), model.q0[None], z, z)


def centrode_lengths(q_tibia, qd_tibia):
    """Arc lengths (m) of the instant-centre path on the femur (fixed centrode) and on the tibia
    (moving centrode) along a motion (n, 3); equal when the centrodes roll without slipping."""
    ic = ok.velocity_instant_centre(q_tibia, qd_tibia)
    rel = ic - q_tibia[:, :2]
    c, s = np.cos(q_tibia[:, 2]), np.sin(q_tibia[:, 2])
    on_tibia = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], -1)
    arc = lambda p: float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
    return arc(ic), arc(on_tibia), ic, on_tibia


def study(body_mass=70.0, knee=ok.KNEE, orthosis=ok.ORTHOSIS):
    """Everything the example reports: dict of arrays and key numbers."""
    t, theta = stride_knee_angle()
    healthy, orth = stride_models(t, theta, knee, orthosis)
    dt = float(np.round(t[1] - t[0], 9))
    sh = jaxmbd.kinematics(healthy, float(t[-1]), dt)
    so = jaxmbd.kinematics(orth, float(t[-1]), dt)
    qh, qo = np.asarray(sh.q), np.asarray(so.q)
    tension = -np.asarray(sh.driver_reactions[:, 0])
    screw = np.asarray(so.driver_reactions[:, 0])
    deviation, distance = ok.motion_deviation(qh[:, 0], qo[:, 0], knee)
    fixed, moving, ic, ic_tibia = centrode_lengths(qh[:, 0], np.asarray(sh.qd[:, 0]))
    numbers = {
        "stride_s": float(t[-1]),
        "flexion_range_deg": [float(np.degrees(theta.min())), float(np.degrees(theta.max()))],
        "quadriceps_tension_N": [float(tension.min()), float(tension.max())],
        "screw_force_N": [float(screw.min()), float(screw.max())],
        "instant_centre_x_mm": [float(1e3 * ic[:, 0].min()), float(1e3 * ic[:, 0].max())],
        "rollback_on_tibia_mm": float(1e3 * np.ptp(ic_tibia[:, 1])),
        "fixed_centrode_mm": 1e3 * fixed,
        "moving_centrode_mm": 1e3 * moving,
        "motion_deviation": deviation,
        "max_ankle_difference_mm": float(1e3 * distance.max()),
        "sit_to_stand": sit_to_stand(body_mass, knee=knee, orthosis=orthosis),
    }
    arrays = {"t": t, "theta": theta, "healthy": sh, "orthosis": so, "tension": tension, "screw": screw}
    arrays |= {"distance": distance, "ic": ic, "ic_tibia": ic_tibia}
    return numbers, arrays


def plot(numbers, a, out, knee=ok.KNEE, orthosis=ok.ORTHOSIS):
    os.makedirs(out, exist_ok=True)
    t, sh, so = a["t"], a["healthy"], a["orthosis"]
    fig, ax = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    ax[0].plot(t, np.degrees(a["theta"]), "k-", lw=3, alpha=0.4, label="measured (CSU)")
    ax[0].plot(t, np.degrees(ok.knee_flexion(sh.q[:, 0])), "b--", label="healthy model")
    ax[0].plot(t, np.degrees(ok.knee_flexion(so.q[:, 0])), "r:", label="orthosis model")
    ax[0].set_ylabel("knee flexion (deg)")
    ax[0].legend(fontsize=8)
    ax[1].plot(t, a["tension"], "b-")
    ax[1].set_ylabel("quadriceps tension (N)")
    ax[2].plot(t, a["screw"], "r-")
    ax[2].set_ylabel("ball-screw force (N)")
    ax[2].set_xlabel("time from heel strike (s)")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "stride_forces.png"), dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(1, 2, figsize=(10, 5))
    circle = np.linspace(0, 2 * np.pi, 100)
    ax[0].plot(knee.condyle_radius * np.cos(circle), knee.condyle_radius * np.sin(circle), "0.6")
    for th, col in zip(np.radians([0.0, 30.0, 60.0]), ("C0", "C1", "C2")):
        p = ok.healthy_pose(knee, th)
        for f, key in ((knee.acl_femur, "acl_tibia"), (knee.pcl_femur, "pcl_tibia")):
            ax[0].plot(*np.array([f, p[key]]).T, "-", color=col)
        top = p["R"] @ knee.tibia_top + p["d"]
        ax[0].plot(*np.array([p["acl_tibia"], p["pcl_tibia"]]).T, "--", color=col, label=f"{np.degrees(th):.0f} deg")
        ax[0].plot(*ok.instant_centre(knee, th), "o", color=col)
        ax[0].plot(*top, "x", color=col)
    ax[0].plot(a["ic"][:, 0], a["ic"][:, 1], "k.", ms=3, label="instant centre, stride")
    ax[0].set_aspect("equal")
    ax[0].set_title("cruciate four-bar (femur frame, m): ligaments, tibial link (dashed), plateau centre (x)", fontsize=8)
    ax[0].legend(fontsize=7)
    ax[1].plot(1e3 * a["ic_tibia"][:, 1], -1e3 * (a["ic_tibia"][:, 0] + 0.5 * knee.tibia_length), "b.")
    ax[1].set_xlabel("anterior along the plateau from its centre (mm)")
    ax[1].set_ylabel("height above the plateau (mm)")
    ax[1].set_title(f"moving centrode: rollback {numbers['rollback_on_tibia_mm']:.1f} mm", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "instant_centre.png"), dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(1, 2, figsize=(10, 4.5))
    for sol, style, label in ((sh, "b-", "healthy"), (so, "r--", "orthosis")):
        p = ok.tibia_point(np.asarray(sol.q[:, 0]), knee)
        ax[0].plot(p[:, 0], p[:, 1], style, label=label)
    ax[0].set_aspect("equal")
    ax[0].set_title("ankle path (femur frame, m)", fontsize=9)
    ax[0].legend(fontsize=8)
    ax[1].plot(t, 1e3 * a["distance"], "k-")
    ax[1].set_xlabel("time from heel strike (s)")
    ax[1].set_ylabel("ankle position difference (mm)")
    ax[1].set_title(f"deviation {100 * numbers['motion_deviation']:.1f} % of the ankle excursion (paper: <= 15 %)", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "deviation.png"), dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(1, 2, figsize=(9, 6), sharey=True)
    for axis, sol, title in ((ax[0], sh, "healthy knee"), (ax[1], so, "injured knee in the orthosis")):
        axis.plot([0.0, 0.0], [0.0, knee.femur_length - knee.condyle_radius], "k-", lw=4, label="femur (base)")
        axis.plot(knee.condyle_radius * np.cos(circle), knee.condyle_radius * np.sin(circle), "k-", lw=1)
        for i, col in zip((0, int(np.argmax(a["theta"]))), ("C0", "C3")):
            q = np.asarray(sol.q[i])
            top, ankle = (ok.tibia_point(q[0], knee, p) for p in (knee.tibia_top, knee.ankle))
            axis.plot(*np.array([top, ankle]).T, "-", color=col, lw=3, label=f"tibia, {np.degrees(a['theta'][i]):.0f} deg")
            axis.plot(*q[1, :2], "o", color=col, ms=8)
            if sol is sh:
                upper = q[1, :2] - knee.patella_radius * np.array([np.cos(q[1, 2]), np.sin(q[1, 2])])
                axis.plot(*np.array([knee.quadriceps_origin, upper]).T, "--", color=col, label="quadriceps")
            else:
                axis.plot(*np.array([q[3, :2], q[4, :2] - (q[3, :2] - q[4, :2])]).T, "-", color="0.4", lw=2)
                axis.plot(*q[3, :2], "s", color=col, ms=7)
        if sol is so:
            u = np.asarray(orthosis.rail_axis) / np.hypot(*orthosis.rail_axis)
            rail = np.asarray(orthosis.rail_point) + np.outer([-0.05, orthosis.motor], u)
            axis.plot(*rail.T, ":", color="0.5", label="ball-screw rail")
        axis.set_aspect("equal")
        axis.set_title(title, fontsize=9)
        axis.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "mechanism.png"), dpi=120)
    plt.close(fig)

    s = numbers["sit_to_stand"]
    th = np.radians(np.linspace(20.0, 100.0, 81))
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(np.degrees(th), s["knee_torque_Nm"] / ok.screw_length(orthosis, th)[1], "k-", label="M / (dL/dtheta)")
    ax.plot(s["flexion_deg"], -s["screw_force_N"], "ro", label="inverse dynamics")
    ax.set_xlabel("seated knee flexion (deg)")
    ax.set_ylabel("ball-screw tension (N)")
    ax.set_title(f"sit-to-stand: M = {s['knee_torque_Nm']:.1f} N m", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "sit_to_stand.png"), dpi=120)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join(HERE, "..", "out", "seed002_orthosis_knee"))
    parser.add_argument("--mass", type=float, default=70.0, help="body mass for sit-to-stand (kg)")
    args = parser.parse_args(argv)
    numbers, arrays = study(args.mass)
    plot(numbers, arrays, args.out)
    print(json.dumps(numbers, indent=2))
    return numbers


if __name__ == "__main__":
    main()
