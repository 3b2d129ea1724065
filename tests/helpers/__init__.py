"""Small shared utilities of the tests (no engine logic is reimplemented here)."""

import importlib.util
import sys

import jax
import jax.numpy as jnp
import numpy as np

import jaxmbd


def rod_inertia(mass, length):
    """Polar moment of a uniform slender rod about its centre (kg m^2)."""
    return mass * length**2 / 12.0


def wrap(angle):
    """Angle(s) wrapped to (-pi, pi]: compare angles modulo 2 pi."""
    return np.angle(np.exp(1j * np.asarray(angle)))


def write_file(folder, name, text):
    """`folder / name` written with `text`: a small input file of a test."""
    p = folder / name
    p.write_text(text)
    return p


def central_difference(f, x, rel_step=1e-6):
    """Central finite-difference gradient of a scalar f at x (1-D float array), step rel_step |x_i|
    (or rel_step where x_i = 0)."""
    x = np.asarray(x, dtype=float)
    grad = np.empty_like(x)
    for i in range(x.size):
        h = rel_step * max(abs(x[i]), 1.0) if x[i] == 0 else rel_step * abs(x[i])
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        grad[i] = (float(f(xp)) - float(f(xm))) / (2 * h)
    return grad


def driven_pendulum(length=0.8, mass=1.3, function=None, gravity=9.81):
    """A uniform rod hinged at one end to the ground origin, its angle driven by `function`
    (a jaxmbd function of t, default Sine). Returns (model, d, J) with d the pivot-to-centre
    distance and J the inertia about the centre."""
    d, inertia = 0.5 * length, rod_inertia(mass, length)
    function = jaxmbd.Sine(amplitude=0.6, omega=3.0, phase=0.0, offset=-1.2) if function is None else function
    phi0 = float(function(0.0)[0])
    model = (
        jaxmbd.ModelBuilder(gravity=(0.0, -gravity))
        .body("rod", mass, inertia, (d * np.cos(phi0), d * np.sin(phi0), phi0))
        .revolute(("ground", "rod"), ((0.0, 0.0), (-d, 0.0)), name="hinge")
        .angle_driver("rod", function, name="motor")
        .build()
    )
    return model, d, inertia


def mechanical_energy_rate(model, sol):
    """d(kinetic + gravity potential)/dt (n,) W from a solution's velocities and accelerations."""
    m, J, g = (np.asarray(x) for x in (model.mass, model.inertia, model.gravity))
    qd, qdd = np.asarray(sol.qd), np.asarray(sol.qdd)
    kinetic = np.sum(m * np.sum(qd[..., :2] * qdd[..., :2], -1) + J * qd[..., 2] * qdd[..., 2], -1)
    return kinetic - np.sum(m * (qd[..., :2] @ g), -1)


@jax.jit
def constraint_jacobians(model, ts, qs):
    """Phi_q (ns, m, n) of `model` at the saved times `ts` (ns,) and coordinates `qs` (ns, nbody, 3):
    one compiled call, not eager per-sample dispatch (seconds per call)."""
    return jax.vmap(lambda t, q: jaxmbd.constraint_system(model, q, jnp.zeros_like(q), t).jac)(ts, qs)


def weakly_determined(result, names):
    """The `names` that a fit's report puts in a weakly determined combination (its
    `identifiability` warnings, whole names only): the parameters it does not call identifiable."""
    return {n for w in result.identifiability if "weakly determined" in w for n in names if n in w.split()}


def load_script(relative_path, name):
    """Import a script of the repository (`examples/x.py`, `benchmarks/x.py`) as module `name`,
    registered in sys.modules so that its dataclasses work."""
    from .paths import ROOT

    spec = importlib.util.spec_from_file_location(name, ROOT / relative_path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
