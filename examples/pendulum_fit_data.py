"""Make examples/data/pendulum-fit.csv, the measured rod angle of examples/pendulum-fit.toml.

    python examples/pendulum_fit_data.py

The zoo pendulum with a rotational spring-damper at its hinge (k = 2 N m/rad, c = 0.1 N m s/rad,
rest angle hanging), released at rest 0.5 rad from hanging and simulated by the engine (RK4,
1 ms) for 3.5 s; the angle is sampled at 100 Hz in degrees with 0.5 deg of Gaussian noise
(seed 0).
"""

import math
import pathlib

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxmbd  # noqa: E402

K, C, START, NOISE_DEG, T1, RATE = 2.0, 0.1, 0.5, 0.5, 3.5, 100
OUT = pathlib.Path(__file__).parent / "data" / "pendulum-fit.csv"


def measured(k=K, c=C, start=START, noise_deg=NOISE_DEG, t1=T1, seed=0):
    """(time (n,) s, rod angle (n,) deg) sampled at RATE Hz with the noise."""
    angle = -math.pi / 2 + start
    model = jaxmbd.models.pendulum(angle=angle)
    spring = jaxmbd.ModelBuilder().body("rod", 1.0, 1.0, (0.0, 0.0, 0.0))
    spring.rotational_spring_damper(("rod", "ground"), k=k, c=c, theta0=-math.pi / 2, name="hinge_spring")
    model = model.replace(forces=spring.build().forces)
    sol = jaxmbd.simulate(model, t1, 1e-3, save_every=1000 // RATE)
    phi = np.degrees(np.asarray(sol.q[:, 0, 2]))
    return np.asarray(sol.t), phi + noise_deg * np.random.default_rng(seed).standard_normal(phi.shape)


if __name__ == "__main__":
    t, phi = measured()
    OUT.parent.mkdir(exist_ok=True)
    np.savetxt(OUT, np.column_stack([t, phi]), delimiter=",", header="time_s,rod_angle_deg", comments="", fmt="%.6f")
    print(f"wrote {OUT} ({len(t)} rows)")
