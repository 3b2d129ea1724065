"""Forward simulation of a right stance of the 7-body gait model standing on fitted contact spheres.

    python examples/simulate_stance_contact.py [--data ../shared/datasets/opensim-subject01] [--out out/simulate_stance_contact]

The contact spheres are first fitted to the right stance's GRF on the prescribed foot motion
(jaxmbd.fitting.problems.foot_contact), or read from a model file written by examples/fit_grf_contact.py
(--contacts out/fit_grf_contact/contact-fit.toml). Then the 7-body sagittal model
(jaxmbd.biomech.gait7 geometry, knee centres fixed at their 0-flexion place, torso welded at the
mean lumbar angle) has its six joint angles prescribed by relative-angle drivers through the
IK (filtered at the fit's cutoff, `foot_contact.CUTOFF`), the pelvis x and y free, the fitted spheres on both feet and gravity. The pelvis tilt is prescribed too by default (its
driver's torque is the residual moment that balances the body, reported); with --free-tilt it
is free as well (3 degrees of freedom): with every joint angle prescribed nothing then balances
the body, which tips over within the stance. It starts from the measured pose and velocity at
right heel strike and is integrated with RK4 through the stance, in the frame of the treadmill
belt (inertial, the ground still). Writes stance_grf.png (right-foot vertical and AP GRF, centre
of pressure, predicted against measured) and pelvis.png (pelvis height and tilt against IK), and
prints the numbers as JSON.
"""

import argparse
import json
import os

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import jaxmbd  # noqa: E402
from jaxmbd import Spline  # noqa: E402
from jaxmbd.biomech import gait7_trial  # noqa: E402
from jaxmbd._contact import ground_reaction  # noqa: E402
from jaxmbd.fitting.problems import foot_contact  # noqa: E402
from jaxmbd.biomech.gait7 import COORDINATES, SIDES, gait7, pose  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
# RK4 step (s; the fitted contacts are soft, about 1e4 N/m) and steps per saved sample.
DT = 2e-3
SAVE_EVERY = 2


def stance_model(segments, knots, coords, contacts, *, free_tilt=False, mu=None, smoothing=None):
    """gait7's bodies and revolutes, the joint angles (and unless `free_tilt` the pelvis tilt)
    driven by splines through `coords` (n, 9) at `knots` (n,) s, and a copy of each foot
    `contacts` element (from the fitted one-body foot model) on both feet (`mu`, `smoothing`
    override the fitted friction; `smoothing` is unused by bristle contacts)."""
    free = ("pelvis_tx", "pelvis_ty") + (("pelvis_tilt",) if free_tilt else ())
    motion = {name: Spline(knots, coords[:, k]) for k, name in enumerate(COORDINATES) if name not in free}
    feet = {
        side: [
            dict(point=c.point, radius=c.radius, stiffness=c.stiffness, exponent=c.exponent, law=c.law,
                 damping=c.damping, mu=c.mu if mu is None else mu, smoothing=c.smoothing if smoothing is None else smoothing,
                 friction=c.friction, tangential_stiffness=c.tangential_stiffness, ground_height=c.ground_height,
                 name=f"{c.name}_{side}")
            for c in contacts
        ]
        for side in SIDES
    }  # fmt: skip
    q0 = pose(segments, dict(zip(COORDINATES, coords[0])))
    return gait7(segments, motion, q0=q0, gravity=(0.0, -foot_contact.G), free=free, contacts=feet)


def initial_state(segments, knots, coords, t0, belt_velocity, h=1e-6):
    """q0, qd0 (7, 3) from the spline-interpolated coordinates at t0 (central differences of
    step h s for the velocity), in the belt frame (x velocities less `belt_velocity`)."""
    splines = [Spline(knots, coords[:, i]) for i in range(len(COORDINATES))]
    at = lambda t: pose(segments, {c: float(sp(t)[0]) for c, sp in zip(COORDINATES, splines)})
    qd = (at(t0 + h) - at(t0 - h)) / (2 * h)
    qd[:, 0] -= belt_velocity
    return at(t0), qd


def simulate_stance(data, stance, contacts, *, duration=None, free_tilt=False, mu=None, smoothing=None):
    """Simulate the right `stance` (a `foot_contact.Stance`) on copies of the foot `contacts` (the
    `GroundContact` elements of a fitted foot model) on both feet. Returns (solution,
    model, dict of the curves on the saved times: measured and predicted right-foot GRF, COP and
    pelvis origin height and tilt, the tilt residual moment N m when prescribed)."""
    files = [os.path.join(data, f) for f in ("subject01_walk_IK.mot", "subject01_walk_grf.mot", "subject01.osim")]
    t0 = round(stance.heel_strike, 3)
    t1 = t0 + round((stance.toe_off - stance.heel_strike if duration is None else duration) / (DT * SAVE_EVERY)) * DT * SAVE_EVERY
    _, knots, coords, segments, _ = gait7_trial.trial_model(*files, cutoff=foot_contact.CUTOFF, window=(t0, t1), moving_knee=False)
    model = stance_model(segments, knots, coords, contacts, free_tilt=free_tilt, mu=mu, smoothing=smoothing)
    q0, qd0 = initial_state(segments, knots, coords, t0, stance.belt_velocity)
    sol = jaxmbd.simulate(model, t1, DT, t0=t0, state0=jaxmbd.State(q0, qd0), save_every=SAVE_EVERY, throw=False)
    t = np.asarray(sol.t)
    force, cop = (np.asarray(v) for v in ground_reaction(model, sol, bodies=["foot_r"]))
    hat = np.asarray(sol.q)[:, 0]
    c, s_ = np.cos(hat[:, 2]), np.sin(hat[:, 2])
    com = np.asarray(segments.hat.com)
    measured = {k: np.interp(t, stance.time, getattr(stance, k)) for k in ("fy", "fx", "cop")}
    ik = {c_: np.interp(t, knots, coords[:, COORDINATES.index(c_)]) for c_ in ("pelvis_ty", "pelvis_tilt")}
    curves = {
        "time": t, "fy": force[:, 1], "fx": force[:, 0], "cop": cop + stance.belt_velocity * (t - t0),
        "pelvis_ty": hat[:, 1] - (s_ * com[0] + c * com[1]), "pelvis_tilt": hat[:, 2],
        **{f"measured_{k}": v for k, v in measured.items()}, **{f"ik_{k}": v for k, v in ik.items()},
    }  # fmt: skip
    if not free_tilt:
        curves["tilt_residual"] = np.asarray(sol.driver_reactions)[:, list(sol.driver_names).index("pelvis_tilt")]
    return sol, model, curves


def summary(sol, curves, body_weight):
    """Status, finiteness, GRF r and RMS (% BW), peak vertical force (BW), COP RMS (m, where the
    measured vertical force exceeds 20 % BW and the predicted one is positive; `cop_loaded_fraction`
    the share of those samples) and pelvis height drift (m) against IK."""
    measured_loaded = curves["measured_fy"] > 0.2 * body_weight
    loaded = measured_loaded & (curves["fy"] > 0) & np.isfinite(curves["cop"])
    drift = curves["pelvis_ty"] - curves["ik_pelvis_ty"]
    return {
        "body_weight_n": body_weight,
        "status": int(sol.status),
        "finite": bool(np.all(np.isfinite(np.asarray(sol.q))) and np.all(np.isfinite(curves["fy"]))),
        "vertical": foot_contact.metrics(curves["fy"], curves["measured_fy"], body_weight),
        "ap": foot_contact.metrics(curves["fx"], curves["measured_fx"], body_weight),
        "peak_vertical_bw": float(np.max(curves["fy"]) / body_weight),
        "cop_rms_m": float(np.sqrt(np.mean((curves["cop"] - curves["measured_cop"])[loaded] ** 2))),
        "cop_loaded_fraction": float(np.sum(loaded) / max(np.sum(measured_loaded), 1)),
        "pelvis_height_max_drift_m": float(np.max(np.abs(drift))),
        "pelvis_height_final_drift_m": float(drift[-1]),
        "pelvis_tilt_max_drift_deg": float(np.rad2deg(np.max(np.abs(curves["pelvis_tilt"] - curves["ik_pelvis_tilt"])))),
        "tilt_residual_rms_nm": float(np.sqrt(np.mean(curves["tilt_residual"] ** 2))) if "tilt_residual" in curves else None,
    }


def plot(curves, numbers, out):
    t = curves["time"]
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    for ax, key, label in ((axes[0], "fy", "vertical"), (axes[1], "fx", "anterior-posterior")):
        ax.plot(t, curves[f"measured_{key}"], "k-", label="measured")
        ax.plot(t, curves[key], "r--", label="forward simulation")
        m = numbers["vertical" if key == "fy" else "ap"]
        ax.set_title(f"right foot {label} GRF: r = {m['r']:.3f}, RMS = {m['rms_bw_pct']:.1f} % BW", fontsize=9)
        ax.set_ylabel("N")
    axes[0].legend(fontsize=8)
    loaded = (curves["measured_fy"] > 0.2 * numbers["body_weight_n"]) & (curves["fy"] > 0)
    axes[2].plot(t[loaded], curves["measured_cop"][loaded], "k-", label="measured")
    axes[2].plot(t[loaded], curves["cop"][loaded], "r--", label="forward simulation")
    axes[2].set_title(f"centre of pressure: RMS {100 * numbers['cop_rms_m']:.1f} cm", fontsize=9)
    axes[2].set_ylabel("x (m, lab)")
    axes[2].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "stance_grf.png"), dpi=120)
    plt.close(fig)
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    axes[0].plot(t, curves["ik_pelvis_ty"], "k-", label="IK")
    axes[0].plot(t, curves["pelvis_ty"], "r--", label="forward simulation")
    axes[0].set_ylabel("pelvis height (m)")
    axes[0].set_title(f"pelvis height drift: max {100 * numbers['pelvis_height_max_drift_m']:.1f} cm", fontsize=9)
    axes[0].legend(fontsize=8)
    axes[1].plot(t, np.rad2deg(curves["ik_pelvis_tilt"]), "k-")
    axes[1].plot(t, np.rad2deg(curves["pelvis_tilt"]), "r--")
    axes[1].set_ylabel("pelvis tilt (deg)")
    axes[1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "pelvis.png"), dpi=120)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=os.path.join(HERE, "..", "..", "shared", "datasets", "opensim-subject01"))
    parser.add_argument("--out", default=os.path.join(HERE, "..", "out", "simulate_stance_contact"))
    parser.add_argument("--contacts", default=None, help="model file with the fitted foot contacts (default: fit them)")
    parser.add_argument("--free-tilt", action="store_true", help="pelvis tilt free too (3 dof; the body tips over)")
    parser.add_argument("--mu", type=float, default=None, help="friction coefficient (default: the fitted one)")
    parser.add_argument("--smoothing", type=float, default=None, help="friction smoothing velocity m/s (default: fitted)")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    trial = foot_contact.load_trial(args.data)
    stance = trial["r"][0]
    foot = jaxmbd.load_model(args.contacts) if args.contacts else foot_contact.fit_grf(stance, trial["l"][0]).model
    sol, _, curves = simulate_stance(args.data, stance, foot_contact.contacts(foot), free_tilt=args.free_tilt, mu=args.mu, smoothing=args.smoothing)
    numbers = summary(sol, curves, stance.body_weight)
    plot(curves, numbers, args.out)
    print(json.dumps(numbers, indent=2))
    return numbers


if __name__ == "__main__":
    main()
