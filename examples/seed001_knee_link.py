"""Seed 001 (Kasai et al. 2022): the knee link model's singular postures, fall and spring-damper
recovery, and the joint torques of the bending motion.

    python examples/seed001_knee_link.py [--out out/seed001_knee_link]

Writes fig07_singular_postures.png (the lock of each input: L3 parallel to L6 under the
theta4 driver of eq. 9, the paper's L3-L5 collinear posture when L6's angle is the input, and
sigma_min of both driven Jacobians), fig08_fall.png (no support), fig09_shrink.png and
fig10_recover.png (spring-damper-actuator of eq. 17-20 between d and r1), fig_torques.png
(inverse dynamics of the bending) and prints the key numbers as JSON.

Values the paper leaves out (parameters of jaxmbd.models.knee_link): bending rate omega =
1 rad/s, links as uniform rods of 20 kg/m (9 kg in all), the extended-knee assembly branch;
eq. 16's p in cm; eq. 17-20's k, c, l0, fa in SI units, positive force pushing d and r1 apart.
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
from jaxmbd.models import knee_link as kl

HERE = os.path.dirname(os.path.abspath(__file__))
STEP = math.radians(0.05)  # input increment per kinematic step, rad
SPAN = math.radians(27.0)  # input sweep of the kinematic runs, rad
NAMES = ("L1", "L2", "L3", "L4", "L5", "L6")


def draw(ax, q, color="k", alpha=1.0, labels=False):
    """Draw the six links of one posture q (6, 3); lengths in mm."""
    for i, (x, y, phi) in enumerate(np.asarray(q)):
        h = 0.5 * kl.LENGTHS[i] * np.array([math.cos(phi), math.sin(phi)])
        a, b = 1000 * (np.array([x, y]) - h), 1000 * (np.array([x, y]) + h)
        ax.plot([a[0], b[0]], [a[1], b[1]], "-o", color=color, alpha=alpha, ms=3, lw=2 if i == 3 else 1.5)
        if labels:
            ax.annotate(NAMES[i], 0.5 * (a + b), fontsize=8, color="tab:blue")
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")


def d_point(q):
    return q[:, 3, :2] - 0.5 * kl.LENGTHS[3] * np.stack([np.cos(q[:, 3, 2]), np.sin(q[:, 3, 2])], -1)


def line_angle(a, b):
    x = np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))
    return np.minimum(x, np.pi - x)


def kinematic_study(omega):
    """Bending run into the theta4 lock and extension run through the L3-L5 posture (one compile)."""
    nsteps, dt = round(SPAN / STEP), STEP / omega
    th0 = kl.THETA4_EXTENDED
    runs = {}
    for name, w in (("bend", omega), ("extend", -omega)):
        model = kl.knee_link(omega=w)
        runs[name] = model, jaxmbd.kinematics(model, nsteps * dt, dt, throw=False)
    model, bend = runs["bend"]
    _, extend = runs["extend"]
    pred4 = kl.dead_point("theta4", start=th0, direction=-1)
    pred6 = kl.dead_point("theta6", start=th0, direction=-1)
    ok = np.asarray(bend.t) < float(bend.t_fail)
    theta4_bend = th0 - omega * np.asarray(bend.t)
    theta4_ext = th0 + omega * np.asarray(extend.t)
    model6 = kl.knee_link(driver="theta6")
    s4 = np.concatenate([np.asarray(jaxmbd.singularity(model, bend)["sigma_min"])[ok][::-1],
                         np.asarray(jaxmbd.singularity(model, extend)["sigma_min"])[1:]])  # fmt: skip
    s6 = np.concatenate([np.asarray(jaxmbd.singularity(model6, bend)["sigma_min"])[ok][::-1],
                         np.asarray(jaxmbd.singularity(model6, extend)["sigma_min"])[1:]])  # fmt: skip
    theta4 = np.concatenate([theta4_bend[ok][::-1], theta4_ext[1:]])
    qs = np.concatenate([np.asarray(bend.q)[ok][::-1], np.asarray(extend.q)[1:]])
    k6 = int(np.argmin(s6))
    numbers = {
        "theta4_lock_predicted_deg (L3 || L6)": math.degrees(pred4),
        "theta4_lock_detected_deg (Newton stops)": math.degrees(th0 - omega * float(bend.t_fail)),
        "L3_L6_angle_at_last_converged_deg": math.degrees(line_angle(qs[0, 2, 2], qs[0, 5, 2])),
        "theta6_lock_predicted_deg (L3-L5 collinear)": math.degrees(pred6),
        "theta6_at_sigma_min_of_L6_driven_jacobian_deg": math.degrees(qs[k6, 5, 2]),
        "theta4_at_L3_L5_posture_deg": math.degrees(theta4[k6]),
        "sigma_min_theta4_driven_at_L3_L5_posture": float(s4[k6]),
    }
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.8))
    draw(axes[0], qs[0], labels=True)
    axes[0].set_title(f"theta4 input locks: L3 || L6, theta4 = {math.degrees(theta4[0]):.2f} deg", fontsize=9)
    draw(axes[1], qs[k6], labels=True)
    axes[1].set_title(f"L6 input locks: L3-L5 collinear (paper fig. 7), theta4 = {math.degrees(theta4[k6]):.2f} deg", fontsize=9)
    axes[2].semilogy(np.degrees(theta4), s4, label="theta4 driven (eq. 9)")
    axes[2].semilogy(np.degrees(theta4), s6, label="L6 angle driven")
    for x, c in ((pred4, "C0"), (kl.posture(theta4[k6])["theta4"], "C1")):
        axes[2].axvline(math.degrees(x), color=c, ls=":")
    axes[2].set_xlabel("theta4 (deg)")
    axes[2].set_ylabel("sigma_min of Phi_q")
    axes[2].legend(fontsize=8)
    fig.tight_layout()
    return fig, numbers, runs["bend"], pred4


def torque_study(model, sol, pred4, omega):
    """Inverse dynamics of the bending motion: driver torque and the weld torques, with the
    energy-rate check tau * dtheta4/dt = dE/dt."""
    t = np.asarray(sol.t)
    ok = t < (kl.THETA4_EXTENDED - pred4 - math.radians(1.0)) / omega
    theta4 = np.degrees(kl.THETA4_EXTENDED - omega * t[ok])
    tau = np.asarray(sol.driver_reactions)[ok, 0]
    names = list(sol.reaction_names)
    weld = {n: np.asarray(sol.reactions)[ok, names.index(n), 0, 2] for n in ("phi12", "phi54")}
    qd, qdd = np.asarray(sol.qd)[ok], np.asarray(sol.qdd)[ok]
    m, j, g = (np.asarray(x) for x in (model.mass, model.inertia, model.gravity))
    rate = np.sum(m * np.sum(qd[..., :2] * qdd[..., :2], -1) + j * qd[..., 2] * qdd[..., 2] - m * (qd[..., :2] @ g), -1)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.plot(theta4, tau, label="driver torque on L4 (eq. 9)")
    ax.plot(theta4, weld["phi12"], label="phi12 weld torque on L1")
    ax.plot(theta4, weld["phi54"], label="phi54 weld torque on L5")
    ax.set_xlabel("theta4 (deg), bending at 1 rad/s")
    ax.set_ylabel("N m")
    ax.invert_xaxis()
    ax.legend(fontsize=8)
    ax.set_title("Inverse dynamics of the bending motion (to 1 deg before the lock)", fontsize=9)
    fig.tight_layout()
    numbers = {
        "driver_torque_Nm_at_90deg": float(tau[0]),
        "driver_torque_Nm_1deg_before_lock": float(tau[-1]),
        "phi54_torque_Nm_max_abs": float(np.max(np.abs(weld["phi54"]))),
        "power_identity_max_error_W": float(np.max(np.abs(-omega * tau - rate))),
        "power_max_W": float(np.max(np.abs(rate))),
    }
    return fig, numbers


def snapshots(ax, q, idx, title):
    for n, i in enumerate(idx):
        draw(ax, q[i], color=plt.cm.viridis(n / max(len(idx) - 1, 1)), alpha=0.9)
    ax.set_title(title, fontsize=9)


def kinetic_study():
    """Sec. 3.2: 2.5 s (T_unit = 1000 dt, dt = 2.5 ms, Runge-Kutta-Gill) from rest, without
    support (the spring-damper with zero constants: same compiled program) and with eq. 17-20."""
    r1 = np.array([0.0, 1.5 * kl.LENGTHS[0]])
    out, numbers = {}, {}
    for name, kw in (("unsupported", {"k": 0.0, "c": 0.0, "fa": 0.0}), ("spring", {})):
        model = kl.knee_link_kinetic(spring=True, **kw)
        sol = jaxmbd.simulate(model, 2.5, 0.0025, solver=jaxmbd.Gill())
        e = jaxmbd.energy(model, sol)
        q = np.asarray(sol.q)
        out[name] = np.asarray(sol.t), q, np.linalg.norm(d_point(q) - r1, axis=1), e
        numbers[f"{name}_max_energy_balance_J"] = float(np.max(np.abs(np.asarray(e["balance"]))))
    t, q, l, e = out["unsupported"]
    i_low = int(np.argmin(l[:400]))
    numbers |= {"l0_mm": 1000 * l[0], "unsupported_l_min_mm": 1000 * l[i_low], "unsupported_t_min_s": t[i_low],
                "unsupported_max_potential_drop_J": float(e["gravity"][0] - np.min(e["gravity"][:i_low]))}  # fmt: skip
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    snapshots(axes[0], q, np.linspace(0, i_low, 6).astype(int), f"No support: falls under its weight, 0-{t[i_low]:.2f} s")
    axes[1].plot(t, 1000 * l, label="no support")
    ts, qs, ls, es = out["spring"]
    i_min = int(np.argmax(np.diff(ls) > 0))
    i_max = i_min + int(np.argmax(ls[i_min : i_min + 300]))
    axes[1].plot(ts, 1000 * ls, label="spring-damper-actuator (eq. 17-20)")
    axes[1].set_xlabel("t (s)")
    axes[1].set_ylabel("|r1 - d| (mm)")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    figs = {"fig08_fall.png": fig}
    fig, ax = plt.subplots(figsize=(6, 5))
    snapshots(ax, qs, np.linspace(0, i_min, 6).astype(int), f"Spring-damper: shrinks (knee flexion), 0-{ts[i_min]:.2f} s")
    figs["fig09_shrink.png"] = fig
    fig, ax = plt.subplots(figsize=(6, 5))
    snapshots(ax, qs, np.linspace(i_min, i_max, 6).astype(int), f"Spring-damper: recovers (extension), {ts[i_min]:.2f}-{ts[i_max]:.2f} s")
    figs["fig10_recover.png"] = fig
    numbers |= {"spring_l_min_mm": 1000 * ls[i_min], "spring_t_min_s": ts[i_min], "spring_l_recovered_mm": 1000 * ls[i_max],
                "spring_t_recovered_s": ts[i_max], "spring_final_l_mm": 1000 * ls[-1],
                "spring_work_max_abs_J": float(np.max(np.abs(np.asarray(es["work"]))))}  # fmt: skip
    return figs, numbers


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join(HERE, "..", "out", "seed001_knee_link"))
    parser.add_argument("--omega", type=float, default=1.0, help="bending rate of eq. 9, rad/s (not in the paper)")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    fig7, numbers, (model, bend), pred4 = kinematic_study(args.omega)
    figs = {"fig07_singular_postures.png": fig7}
    fig_t, n_t = torque_study(model, bend, pred4, args.omega)
    figs["fig_torques.png"] = fig_t
    kin_figs, n_k = kinetic_study()
    figs |= kin_figs
    for name, fig in figs.items():
        fig.savefig(os.path.join(args.out, name), dpi=120)
        plt.close(fig)
    numbers |= n_t | n_k
    print(json.dumps(numbers, indent=2))
    return numbers


if __name__ == "__main__":
    main()
