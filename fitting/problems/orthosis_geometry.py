"""Orthosis geometry: the geometry and spring of the seed-002 knee orthosis fitted to the healthy knee.

The healthy knee (`jaxmbd.models.orthosis_knee`) is a crossed four-bar: its tibia turns about a
moving instant centre and translates (femoral rollback). The orthosis is a one-dof hinge, so a
tibia in it turns about one fixed point. "Reproducing the healthy motion" is taken here as: at
every measured flexion theta (the same tibia angle in both), the tibia's position in the
orthosis is as close as possible to its position in the healthy knee. Since the angles agree,
the two tibia poses differ by a translation only, the same for every tibia point: with the
hinge at femur point `hinge_femur` h_f and tibia point (femur frame, extension) `hinge_tibia`
h_t, the tibia moves as p -> R(theta) p + h_f - R(theta) h_t, so the fit is well posed and its
optimum is a linear least-squares problem (the closed-form check of the tests).

Two free sets: "pivot" (2 parameters: the hinge point, h_f = h_t, the tibia where the healthy
one is at extension; an `OrthosisGeometry.hinge`) and "pivot+attachment" (4: h_f and h_t apart,
i.e. the lower shell strapped to the tibia with an offset). The tibia-path residuals are solved
by the jaxmbd kinematic analysis of the orthosis model with its ball screw replaced by the
measured flexion (an angle driver on the tibia).

The spring: with the fitted geometry the orthosis is driven by its ball screw along the stride
(screw length: closed-form slider-crank, `orthosis_knee.screw_length`) and the screw force comes
from inverse dynamics. A rotational spring at the hinge (k N m/rad, rest flexion rad) or a
linear spring parallel to the screw (k N/m, rest length m) is fitted so that the RMS screw
force over the stride is smallest.

Lengths m, angles rad, forces N, in the femur frame of `orthosis_knee` (x anterior, y proximal,
origin at the condyle centre) unless a name says otherwise.
"""

import dataclasses
import math
import os
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jaxtyping import Array, ArrayLike, Float

import jaxmbd
import jaxmbd.datasets as datasets
from jaxmbd.geometry import rotate, rotation_matrix
from jaxmbd.models import orthosis_knee as ok

from ..optimize import least_squares
from ..params import Parameter, ParameterSet
from ..result import FitResult

GEOMETRY_SETS = ("pivot", "pivot+attachment")
SPRINGS = ("rotational", "linear")
SPRING_NAME = "orthosis_spring"
# Box for every hinge coordinate (m): within 6 cm of the condyle centre (chosen).
HINGE_BOX = 0.06


# data ------------------------------------------------------------------------------------------
def stride_flexion(trial: datasets.PlanarGaitTrial | None = None, cutoff: float = 6.0) -> tuple[np.ndarray, np.ndarray]:
    """(t (n,) s from 0, flexion (n,) rad) of the first full right stride of a CSU trial (default
    the embedded one): `jaxmbd.datasets.stride_knee_flexion`, as examples/seed002_orthosis_knee.py."""
    return datasets.stride_knee_flexion(datasets.load_default() if trial is None else trial, cutoff)


def _span(t):
    dt = float(np.round(t[1] - t[0], 9))
    if not np.allclose(np.diff(t), dt) or t[0] != 0.0:
        raise ValueError("samples must start at t = 0 and be evenly spaced")
    return float(t[-1]), dt


def healthy_motion(t: Float[np.ndarray, " n"], theta: Float[np.ndarray, " n"], knee: ok.KneeGeometry = ok.KNEE) -> Float[np.ndarray, "n 3"]:
    """Tibia coordinates (n, 3) of the healthy knee driven through the flexions theta (n,) at t."""
    model = ok.healthy_knee(knee, knee_angle=jaxmbd.Spline(t, theta).prepared())
    return _checked(_tibia_path(model, jnp.asarray(t, float)))


# models ----------------------------------------------------------------------------------------
def flexion_driven(model: jaxmbd.Model, t: Float[np.ndarray, " n"], theta: Float[np.ndarray, " n"]) -> jaxmbd.Model:
    """`model` (an orthosis knee) with its drivers replaced by the flexion theta(t) on the tibia
    (the driver is built on a one-body model, so the tibia must be the model's first body)."""
    if model.body_names[0] != "tibia":
        raise ValueError(f"the tibia must be the first body, got {model.body_names}")
    tibia = jaxmbd.ModelBuilder().body("tibia", 1.0, 1.0, (0.0, 0.0, 0.0))
    tibia.angle_driver("tibia", ok.flexion_to_tibia_angle(jaxmbd.Spline(t, theta)).prepared(), name="knee")
    return model.replace(drivers=tibia.build().drivers)


def motion_model(t: Float[np.ndarray, " n"], theta: Float[np.ndarray, " n"], knee: ok.KneeGeometry = ok.KNEE, orthosis: ok.OrthosisGeometry = ok.ORTHOSIS) -> jaxmbd.Model:
    """The orthosis knee assembled at extension and driven by the flexions theta (n,) at t (n,)."""
    return flexion_driven(ok.orthosis_knee(knee, orthosis), t, theta)


def _joint(model, name):
    for gi, g in enumerate(model.joints):
        if name in g.names:
            return gi, list(g.names).index(name)
    raise ValueError(f"model has no joint {name!r}")


def _set_hinge_point(side):
    """Setter placing the hinge on the femur (`side` "femur": ground point) or on the tibia
    ("tibia": the shell point at femur-frame coordinates given at extension) or both ("both")."""

    def setter(model, point):
        gi, row = _joint(model, "hinge")
        shell = model.q0[model.body_index("shell") - 1]  # assembled at extension
        local = rotate(-shell[2], point - shell[:2])
        family = model.joints[gi]
        pi = family.points_i.at[row].set(point) if side in ("femur", "both") else family.points_i
        pj = family.points_j.at[row].set(local) if side in ("tibia", "both") else family.points_j
        return eqx.tree_at(lambda m: (m.joints[gi].points_i, m.joints[gi].points_j), model, (pi, pj))

    return setter


def geometry_parameters(
    model: jaxmbd.Model, which: str = "pivot+attachment", start: Mapping[str, npt.ArrayLike] | None = None, extra: Sequence[Parameter] = ()
) -> ParameterSet:
    """`ParameterSet` of the hinge geometry of an orthosis `model` built at extension.

    `which`: "pivot" -> `hinge` (2,) m, one point on femur and tibia; "pivot+attachment" ->
    `hinge_femur` and `hinge_tibia` (2,) m each. `start`: {name: (2,)} start values (default the
    model's hinge, `OrthosisGeometry.hinge`). `extra`: further `Parameter`s (e.g. to make a pair
    unidentifiable on purpose). Boxes of +-`HINGE_BOX` m.
    """
    if which not in GEOMETRY_SETS:
        raise ValueError(f"which must be one of {GEOMETRY_SETS}, got {which!r}")
    gi, row = _joint(model, "hinge")
    current = tuple(np.asarray(model.joints[gi].points()[0][row]))
    names = {"pivot": (("hinge", "both"),), "pivot+attachment": (("hinge_femur", "femur"), ("hinge_tibia", "tibia"))}[which]
    start = {} if start is None else start
    box = ("box", -HINGE_BOX, HINGE_BOX)
    free = [Parameter(n, transform=box, initial=tuple(np.asarray(start.get(n, current)).tolist()), unit="m", setter=_set_hinge_point(s)) for n, s in names]
    return ParameterSet(model, free + list(extra))


def hinge_points(values: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """(hinge on the femur, hinge on the tibia) (2,) each from fitted `values` {name: float}."""
    if "hinge[0]" in values:
        h = np.array([values["hinge[0]"], values["hinge[1]"]])
        return h, h
    pick = lambda n: np.array([values[f"{n}[0]"], values[f"{n}[1]"]])
    return pick("hinge_femur"), pick("hinge_tibia")


# motion fit ------------------------------------------------------------------------------------
def tibia_points(q_tibia: Float[Array, "n 3"], point: npt.ArrayLike | None, knee: ok.KneeGeometry = ok.KNEE) -> Float[Array, "n 2"]:
    """Global positions (n, 2) of the tibia point `point` (2,), given in the femur frame at
    extension, for tibia coordinates q_tibia (n, 3); jnp, traceable."""
    com = knee.tibia_top + 0.5 * (knee.ankle - knee.tibia_top)
    local = jnp.asarray(rotation_matrix(math.pi / 2) @ (np.asarray(point, float) - com))
    return q_tibia[:, :2] + rotate(q_tibia[:, 2], jnp.broadcast_to(local, q_tibia[:, :2].shape))


def path_residuals(
    params: ParameterSet, t: Float[np.ndarray, " n"], target: Float[ArrayLike, "n 2"], point: npt.ArrayLike | None = None, knee: ok.KneeGeometry = ok.KNEE
) -> Callable[[Float[ArrayLike, " p"]], Float[Array, " 2n"]]:
    """Residual function z -> (2 n,) m / sqrt(n): the tibia point `point` (default the ankle)
    in the orthosis model at z minus its `target` positions (n, 2); half its squared norm is
    half the mean squared distance."""
    point = knee.ankle if point is None else point
    target = jnp.asarray(target)
    scale = 1.0 / math.sqrt(len(t))

    def residuals(z):
        return scale * (tibia_points(tibia_path(params.apply(None, z), t), point, knee) - target).reshape(-1)

    return residuals


def tibia_path(model: jaxmbd.Model, t: Float[ArrayLike, " n"]) -> Float[Array, "n 3"]:
    """Tibia coordinates (n, 3) of a zero-dof `model` at the times t (n,) by Newton-Raphson from
    the previous sample (positions only: the part of `jaxmbd.kinematics` the motion fit needs);
    NaN if any solve fails. Traceable, gradients by the implicit function theorem."""

    def step(q_prev, ti):
        q, converged = jaxmbd.solve_position(model, ti, q_prev)
        return q, (q[0], converged)

    _, (q, converged) = jax.lax.scan(step, model.q0, jnp.asarray(t, float))
    return jnp.where(jnp.all(converged), q, jnp.nan)


_tibia_path = jaxmbd.jit(tibia_path)


def _checked(q):
    q = np.asarray(q)
    if not np.all(np.isfinite(q)):
        raise jaxmbd.SimulationError("the position solve failed along the stride")
    return q


def orthosis_motion(params: ParameterSet, z: Float[ArrayLike, " p"], t: Float[np.ndarray, " n"]) -> Float[np.ndarray, "n 3"]:
    """Tibia coordinates (n, 3) of the flexion-driven orthosis model at z."""
    return _checked(_tibia_path(params.apply(None, jnp.asarray(z)), jnp.asarray(t, float)))


def closed_form_hinge(theta: np.ndarray, d: npt.ArrayLike, which: str = "pivot+attachment") -> tuple[np.ndarray, np.ndarray]:
    """Linear least squares of the tibia translations d (n, 2) (healthy pose: p -> R p + d) by a
    hinge, d ~ h_f - R(theta) h_t: returns (h_f, h_t) (2,) each. Independent of jaxmbd."""
    rot = np.array([rotation_matrix(-x) for x in theta])
    if which == "pivot":
        a = (np.eye(2)[None] - rot).reshape(-1, 2)
        h = np.linalg.lstsq(a, np.asarray(d).reshape(-1), rcond=None)[0]
        return h, h
    a = np.concatenate([np.broadcast_to(np.eye(2), rot.shape), -rot], axis=2).reshape(-1, 4)
    x = np.linalg.lstsq(a, np.asarray(d).reshape(-1), rcond=None)[0]
    return x[:2], x[2:]


def fit_geometry(
    t: Float[np.ndarray, " n"],
    theta: Float[np.ndarray, " n"],
    which: str = "pivot+attachment",
    knee: ok.KneeGeometry = ok.KNEE,
    orthosis: ok.OrthosisGeometry = ok.ORTHOSIS,
    out: str | os.PathLike[str] | None = None,
    progress: bool = False,
    max_iter: int = 50,
) -> tuple[FitResult, ParameterSet, dict[str, Any], dict[str, np.ndarray]]:
    """Fit the hinge to the healthy knee's tibia path along flexions theta (n,) at t (n,) s.

    Returns (result `FitResult`, params, report dict: deviation (`motion_deviation`, fraction)
    and RMS / largest tibia-point distance (mm) before (the seed's hinge) and after, the fitted
    hinge points (mm); tibia motions {"healthy", "before", "after"} (n, 3))."""
    qh = healthy_motion(t, theta, knee)
    params = geometry_parameters(motion_model(t, theta, knee, orthosis), which)
    target = np.asarray(tibia_points(jnp.asarray(qh), knee.ankle, knee))
    result = least_squares(path_residuals(params, t, target, knee=knee), params, max_iter=max_iter, out=out, progress=progress)
    before, after = orthosis_motion(params, params.z0, t), orthosis_motion(params, result.z, t)
    femur, tibia = hinge_points(result.values)
    report = {"geometry": which, "before": deviation_numbers(qh, before, knee), "after": deviation_numbers(qh, after, knee)}
    report |= {"hinge_femur_mm": (1e3 * femur).tolist(), "hinge_tibia_mm": (1e3 * tibia).tolist(), "status": result.status}
    return result, params, report, {"healthy": qh, "before": before, "after": after}


def deviation_numbers(q_healthy: npt.ArrayLike, q_orthosis: npt.ArrayLike, knee: ok.KneeGeometry = ok.KNEE) -> dict[str, float]:
    """`motion_deviation` (fraction of the ankle excursion) and RMS / largest distance (mm)."""
    dev, distance = ok.motion_deviation(q_healthy, q_orthosis, knee)
    return {"deviation": dev, "rms_distance_mm": float(1e3 * np.sqrt(np.mean(distance**2))), "max_distance_mm": float(1e3 * distance.max())}


# spring fit ------------------------------------------------------------------------------------
def chain_geometry(femur: np.ndarray, tibia: np.ndarray, orthosis: ok.OrthosisGeometry = ok.ORTHOSIS) -> ok.OrthosisGeometry:
    """`OrthosisGeometry` of the hinge and slider-crank for hinge points `femur`, `tibia` (2,):
    the shell (and its lever pin) is shifted by femur - tibia at extension."""
    pin = np.asarray(orthosis.lever_pin) + np.asarray(femur) - np.asarray(tibia)
    return dataclasses.replace(orthosis, hinge=tuple(map(float, femur)), lever_pin=tuple(map(float, pin)))


def screw_model(
    geometry: ParameterSet,
    z: Float[ArrayLike, " p"],
    t: Float[np.ndarray, " n"],
    theta: Float[np.ndarray, " n"],
    spring: str | None = None,
    knee: ok.KneeGeometry = ok.KNEE,
    orthosis: ok.OrthosisGeometry = ok.ORTHOSIS,
) -> tuple[jaxmbd.Model, np.ndarray]:
    """The orthosis with the hinge of `geometry` at z (a `geometry_parameters` set), driven by its
    ball screw through the closed-form lengths (n,) m for flexions theta (n,) at t (n,); returns
    (model, lengths). Optional spring `SPRING_NAME`, at k = 0 and the rest value at the stride's
    mean: "rotational" (ground -> shell about the hinge, k N m/rad; rest flexion theta0 - pi/2)
    or "linear" (motor -> stock along the screw, k N/m, rest length l0 m)."""
    femur, tibia = hinge_points({n: float(v) for n, v in geometry.values(jnp.asarray(z)).items()})
    lengths = ok.screw_length(chain_geometry(femur, tibia, orthosis), theta)[0]
    mb = ok.orthosis_knee_builder(knee, orthosis, screw=jaxmbd.Spline(t, lengths))
    if spring == "rotational":
        mb.rotational_spring_damper(("ground", "shell"), theta0=math.pi / 2 + float(np.mean(theta)), name=SPRING_NAME)
    elif spring == "linear":
        motor = np.asarray(orthosis.rail_point) + orthosis.motor * np.asarray(orthosis.rail_axis) / math.hypot(*orthosis.rail_axis)
        mb.spring_damper(("ground", "stock"), (motor, (0.0, 0.0)), l0=float(np.mean(lengths)), name=SPRING_NAME)
    elif spring is not None:
        raise ValueError(f"spring must be one of {SPRINGS} or None, got {spring!r}")
    return geometry.apply(mb.build(), jnp.asarray(z)), lengths


def spring_parameters(model: jaxmbd.Model, spring: str) -> ParameterSet:
    """`ParameterSet` of the spring of a `screw_model`, started at its values: `k` (identity: a
    negative value would mean the best spring pushes the wrong way) and `rest_flexion` (rad) or
    `rest_length` (m)."""
    k = Parameter(f"forces.{SPRING_NAME}.k", unit="N m/rad" if spring == "rotational" else "N/m", name="k")
    if spring == "rotational":
        force = model.forces[[f.name for f in model.forces].index(SPRING_NAME)]
        if not isinstance(force, jaxmbd.RotationalSpringDamper):
            raise ValueError(f"the rotational spring's parameters need a rotational spring {SPRING_NAME!r}, the model has a {type(force).__name__}")
        rest = Parameter("rest_flexion", initial=float(force.theta0) - math.pi / 2, unit="rad", setter=_set_rest_flexion)
    else:
        rest = Parameter(f"forces.{SPRING_NAME}.l0", unit="m", name="rest_length")
    return ParameterSet(model, [k, rest])


def _set_rest_flexion(model, rest):
    index = [f.name for f in model.forces].index(SPRING_NAME)
    return eqx.tree_at(lambda m: m.forces[index].theta0, model, math.pi / 2 + rest)


def force_residuals(params: ParameterSet, sol: jaxmbd.Solution) -> Callable[[Float[ArrayLike, " p"]], Float[Array, " n"]]:
    """z -> ball-screw force (n,) N / sqrt(n) by inverse dynamics along the motion `sol` of the
    screw-driven model (a kinematic `Solution`: the screw prescribes the motion, so it does not
    depend on the spring); half its squared norm is half the mean square force."""
    scale = 1.0 / math.sqrt(len(sol.t))
    t, q, qd, qdd = sol.t, sol.q, sol.qd, sol.qdd
    return lambda z: scale * jaxmbd.inverse_dynamics(params.apply(None, jnp.asarray(z)), t, q, qd, qdd)["driver_reactions"][:, 0]


def fit_spring(
    geometry: ParameterSet,
    z_geometry: Float[ArrayLike, " p"],
    t: Float[np.ndarray, " n"],
    theta: Float[np.ndarray, " n"],
    spring: str = "rotational",
    knee: ok.KneeGeometry = ok.KNEE,
    orthosis: ok.OrthosisGeometry = ok.ORTHOSIS,
    out: str | os.PathLike[str] | None = None,
    progress: bool = False,
    max_iter: int = 50,
) -> tuple[FitResult, ParameterSet, dict[str, Any], dict[str, np.ndarray]]:
    """Fit the spring (k, rest) minimising the RMS ball-screw force with the hinge at z_geometry.

    Returns (result `FitResult`, params, report dict: the fitted k and rest (flexion deg or length
    mm), RMS / peak screw force N without and with the spring; forces {"without", "with"} (n,) N
    and the screw "lengths" (n,) m)."""
    bare, lengths = screw_model(geometry, z_geometry, t, theta, knee=knee, orthosis=orthosis)
    sol = jaxmbd.kinematics(bare, *_span(t))  # the motion, the same with any spring
    model, _ = screw_model(geometry, z_geometry, t, theta, spring, knee=knee, orthosis=orthosis)
    params = spring_parameters(model, spring)
    result = least_squares(force_residuals(params, sol), params, max_iter=max_iter, out=out, progress=progress)
    f0, f1 = np.asarray(sol.driver_reactions[:, 0]), math.sqrt(len(t)) * np.asarray(result.residuals)
    if spring == "rotational":
        rest = {"rest_flexion_deg": math.degrees(result.values["rest_flexion"])}
    else:
        rest = {"rest_length_mm": 1e3 * result.values["rest_length"]}
    report = {"spring": spring, "k": result.values["k"], "k_unit": params.units[0], **rest}
    report["rms_force_N"] = {"without": rms(f0), "with": rms(f1)}
    report["peak_force_N"] = {"without": float(np.abs(f0).max()), "with": float(np.abs(f1).max())}
    report["status"] = result.status
    return result, params, report, {"without": f0, "with": f1, "lengths": lengths}


def rms(x: npt.ArrayLike) -> float:
    """Root mean square of x (n,)."""
    return float(np.sqrt(np.mean(np.square(x))))


def closed_form_spring(
    f0: npt.ArrayLike, theta: npt.ArrayLike, lengths: npt.ArrayLike, dl_dtheta: float | np.ndarray, spring: str = "rotational"
) -> tuple[float, float]:
    """Least-squares spring (k, rest) for the screw force f0 (n,) N without a spring: by virtual
    work a spring adds k (theta - rest) / (dL/dtheta) (rotational) or k (L - rest) (linear) to the
    needed screw force, linear in (k, k rest). Independent of jaxmbd."""
    u = np.asarray(theta) / dl_dtheta if spring == "rotational" else np.asarray(lengths)
    v = -1.0 / dl_dtheta if spring == "rotational" else -np.ones_like(u)
    (k, k_rest), *_ = np.linalg.lstsq(np.stack([u, v], 1), -np.asarray(f0), rcond=None)
    return float(k), float(k_rest / k)
