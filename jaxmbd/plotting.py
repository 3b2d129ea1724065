"""Matplotlib helpers: draw a configuration, animate a trajectory, time series and stride curves.

Host-side only (NumPy). Importing this module never selects a matplotlib backend; pick one
yourself (e.g. `matplotlib.use("Agg")` on a headless machine) before the first figure.
Lengths are drawn in metres, in the global frame (x right, y up).
"""

import math
import pathlib
from typing import NamedTuple

import numpy as np

from ._solution import driver_unit
from .geometry import rotate

_COMPONENTS = {"x": 0, "y": 1, "phi": 2}
_DERIVATIVE = {"": ("q", ""), "_dot": ("qd", "/s"), "_ddot": ("qdd", "/s^2")}
_REACTION = {"Fx": (0, "N"), "Fy": (1, "N"), "Tz": (2, "N m")}


class Drawing(NamedTuple):
    """Artists of `draw_model`, keyed by name: `links` {body: Line2D} (x, y data in m, the
    body's points in drawing order), `joints` {joint: [Circle]}, `springs` {force: Line2D},
    `contacts` {force: [Circle]}, `arrows` (a Quiver or None), `ax` the Axes."""

    ax: object
    links: dict
    joints: dict
    springs: dict
    contacts: dict
    arrows: object


def _pyplot():
    import matplotlib.pyplot as plt

    return plt


def _global(q_aug, body, s):
    """Global position (2,) m of body-fixed point s (2,) m on `body` (augmented index)."""
    x, y, phi = q_aug[body]
    return np.array([x, y]) + rotate(phi, np.asarray(s, float))


def _constraint_points(model):
    """[(body, s (2,))] of every body-fixed point of the joints and drivers."""
    out = []
    for group in model.constraint_families:
        for attr, bodies in (("points_i", group.body_i), ("points_j", group.body_j)):
            points = getattr(group, attr, None)
            if points is None:
                continue
            out.extend(zip(bodies, np.asarray(points, float)))
    return out


# (body, body-fixed point, radius) attribute names of force elements, duck-typed: spring-dampers,
# GroundContact (a circle on body_j), CircleContact (a circle on each body), single-body elements
_ATTACHMENTS = (("body_i", "points_i", None), ("body_j", "points_j", None), ("body_j", "point", "radius"),
                ("body", "point", "radius"), ("body_i", "point_i", "radius_i"), ("body_j", "point_j", "radius_j"))  # fmt: skip


def _attachments(force):
    """[(body, s (2,) m, radius m or None)] of one force element's body-fixed points."""
    out, seen = [], set()
    for b_attr, p_attr, r_attr in _ATTACHMENTS:
        body, point = getattr(force, b_attr, None), getattr(force, p_attr, None)
        if isinstance(body, int) and point is not None and np.ndim(point) == 1 and p_attr not in seen:
            seen.add(p_attr)
            radius = getattr(force, r_attr, None) if r_attr else None
            out.append((body, np.asarray(point, float), None if radius is None else float(np.asarray(radius))))
    return out


def _force_points(model):
    """[(body, s (2,))] of the body-fixed attachment points of the force elements."""
    return [(body, s) for force in model.forces for body, s, _ in _attachments(force)]


def _unique(points, tol=1e-12):
    kept = []
    for p in points:
        if all(np.linalg.norm(p - k) > tol for k in kept):
            kept.append(p)
    return kept


def _body_outline(points, centre):
    """Points of one body in drawing order: a segment for two, a closed polygon (sorted by
    angle around their mean) for three or more, centre-to-point for one, the centre for none."""
    if not points:
        return np.array([centre])
    if len(points) == 1:
        return np.array([centre, points[0]])
    if len(points) == 2:
        return np.array(points)
    pts = np.array(points)
    mean = pts.mean(0)
    order = np.argsort(np.arctan2(pts[:, 1] - mean[1], pts[:, 0] - mean[0]))
    return np.vstack([pts[order], pts[order[:1]]])


def _zigzag(a, b, coils=6, width=None):
    """(2 coils + 3, 2) polyline of a zigzag spring from a (2,) to b (2,) m."""
    d = b - a
    length = float(np.hypot(*d))
    if length == 0.0:
        return np.array([a, b])
    u, n = d / length, np.array([-d[1], d[0]]) / length
    width = 0.08 * length if width is None else width
    s = np.linspace(0.15, 0.85, 2 * coils + 1)
    side = np.where(np.arange(s.size) % 2 == 1, 1.0, -1.0) * width
    side[[0, -1]] = 0.0
    middle = a + np.outer(s * length, u) + np.outer(side, n)
    return np.vstack([a, middle, b])


def _ground_hatch(ax, points, size):
    """Hatched strips under ground points, width and height proportional to `size` (m)."""
    from matplotlib.patches import Rectangle

    for p in points:
        w, h = 0.12 * size, 0.03 * size
        ax.add_patch(Rectangle((p[0] - w / 2, p[1] - h), w, h, hatch="////", fill=False, lw=0, color="0.4"))
        ax.plot([p[0] - w / 2, p[0] + w / 2], [p[1], p[1]], color="0.3", lw=1)


def draw_model(model, q=None, ax=None, *, forces=None, force_scale=None, joint_radius=None, color="C0", labels=False):
    """Draw a configuration of `model`: bodies as links between their joint points, joints as
    circles, ground points hatched, spring-dampers as zigzags, contact circles, GRF arrows.

    **Arguments:**
    - `q`: (nbody, 3) [x m, y m, phi rad]; default `model.q0`.
    - `ax`: a matplotlib Axes; default a new figure's.
    - `forces`: optional arrows `(points (k, 2) m, vectors (k, 2) N)` in the global frame, e.g.
      ground reaction forces at the centre of pressure; `force_scale` m/N (default: the largest
      arrow is 0.3 of the model's size).
    - `joint_radius`: m (default 2 % of the model's size); `labels`: annotate body names.

    Returns a `Drawing` with the artists; the axes get equal aspect and labels in m.
    """
    plt = _pyplot()
    if ax is None:
        ax = plt.subplots()[1]
    q = np.asarray(model.q0 if q is None else q, float).reshape(model.nbody, 3)
    q_aug = np.vstack([np.zeros(3), q])
    per_body = {b: [] for b in range(model.nbody + 1)}
    for body, s in _constraint_points(model) + _force_points(model):
        per_body[body].append(s)
    globals_ = {b: [_global(q_aug, b, s) for s in _unique(pts)] for b, pts in per_body.items()}
    every = np.array([p for pts in globals_.values() for p in pts] + list(q[:, :2]))
    size = float(np.max(np.ptp(every, axis=0))) if len(every) > 1 else 1.0
    size = size if size > 0 else 1.0
    radius = 0.02 * size if joint_radius is None else joint_radius

    links = {}
    for b, name in enumerate(model.body_names, start=1):
        outline = _body_outline(globals_[b], q[b - 1, :2])
        (links[name],) = ax.plot(outline[:, 0], outline[:, 1], "-", color=color, lw=2.5, solid_capstyle="round", zorder=2)
        if labels:
            ax.annotate(name, tuple(q[b - 1, :2]), fontsize=8, color=color, xytext=(3, 3), textcoords="offset points")
    _ground_hatch(ax, _unique(globals_[0]), size)
    joints = _draw_joints(ax, model, q_aug, radius, color)
    springs, contacts = _draw_forces(ax, model, q_aug, size)
    arrows = None
    if forces is not None:
        points, vectors = (np.atleast_2d(np.asarray(a, float)) for a in forces)
        scale = force_scale or 0.3 * size / max(float(np.max(np.hypot(*vectors.T))), 1e-12)
        arrows = ax.quiver(points[:, 0], points[:, 1], vectors[:, 0], vectors[:, 1], angles="xy",
                           scale_units="xy", scale=1.0 / scale, color="C3", width=0.006, zorder=5)  # fmt: skip
        ax.update_datalim(np.vstack([points, points + scale * vectors]))
        ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return Drawing(ax, links, joints, springs, contacts, arrows)


def _draw_joints(ax, model, q_aug, radius, color):
    """Circles at revolute and rigid joints (on the second body's point), dashed slide lines of
    translational joints, dotted massless links of distance constraints."""
    from matplotlib.patches import Circle

    joints = {}
    for g in model.joints:
        if g.family in ("revolute", "rigid"):
            for name, bj, s in zip(g.names, g.body_j, np.asarray(g.points_j)):
                circle = Circle(tuple(_global(q_aug, bj, s)), radius, facecolor="white", edgecolor="k", lw=1.2, zorder=4)
                joints[name] = [ax.add_patch(circle)]
        elif g.family == "translational":
            for name, bi, s, axis in zip(g.names, g.body_i, np.asarray(g.points_i), np.asarray(g.axis)):
                p, u = _global(q_aug, bi, s), rotate(q_aug[bi, 2], axis / np.linalg.norm(axis))
                joints.setdefault(name, []).extend(ax.plot(*np.array([p - 10 * radius * u, p + 10 * radius * u]).T, "--", color="0.4", lw=1))
        elif g.family == "distance":
            for name, bi, bj, si, sj in zip(g.names, g.body_i, g.body_j, np.asarray(g.points_i), np.asarray(g.points_j)):
                a, b = _global(q_aug, bi, si), _global(q_aug, bj, sj)
                joints.setdefault(name, []).extend(ax.plot([a[0], b[0]], [a[1], b[1]], ":", color=color, lw=1.5))
    return joints


def _draw_forces(ax, model, q_aug, size):
    """Zigzags of spring-dampers, circles of contact elements ({name: [Circle]}) and the
    ground line of ground contacts (`ground_height` m, `ground_angle` rad)."""
    from matplotlib.patches import Circle

    springs, contacts = {}, {}
    for force in model.forces:
        if type(force).__name__ == "SpringDamper":
            a = _global(q_aug, force.body_i, force.points_i)
            b = _global(q_aug, force.body_j, force.points_j)
            (springs[force.name],) = ax.plot(*_zigzag(a, b, width=0.02 * size).T, color="C2", lw=1.2, zorder=3)
        for body, s, radius in _attachments(force):
            if radius is not None:
                circle = Circle(tuple(_global(q_aug, body, s)), radius, fill=False, edgecolor="C1", lw=1.5, zorder=3)
                contacts.setdefault(force.name, []).append(ax.add_patch(circle))
        if getattr(force, "ground_height", None) is not None:
            _ground_line(ax, force, q_aug, size)
    return springs, contacts


def _ground_line(ax, force, q_aug, size):
    """The ground line of a ground contact under its circle, 1.5 `size` long, hatched below."""
    angle = float(np.asarray(getattr(force, "ground_angle", 0.0)))
    u = np.array([math.cos(angle), math.sin(angle)])
    origin = np.array([0.0, float(np.asarray(force.ground_height))])
    centre = _global(q_aug, force.body_j, force.point)
    foot = origin + np.dot(centre - origin, u) * u
    ends = np.array([foot - 0.75 * size * u, foot + 0.75 * size * u])
    ax.plot(ends[:, 0], ends[:, 1], color="0.3", lw=1, zorder=1)
    below = ends - 0.03 * size * np.array([-u[1], u[0]])
    ax.fill(np.r_[ends[:, 0], below[::-1, 0]], np.r_[ends[:, 1], below[::-1, 1]], hatch="////", fill=False, lw=0, color="0.5", zorder=1)


def _limits(model, q_frames):
    """(xlim, ylim) that hold every frame's drawn points (q_frames (nf, nbody, 3)), 10 % margin."""
    pts = []
    cpoints = _constraint_points(model) + _force_points(model)
    for q in q_frames:
        q_aug = np.vstack([np.zeros(3), q])
        pts.extend(_global(q_aug, b, s) for b, s in cpoints)
        pts.extend(q[:, :2])
    pts = np.array(pts)
    lo, hi = pts.min(0), pts.max(0)
    pad = 0.1 * max(float(np.max(hi - lo)), 1e-3)
    return (lo[0] - pad, hi[0] + pad), (lo[1] - pad, hi[1] + pad)


def animate(model, solution, path, *, fps=30, every=1, dpi=80, **draw_options):
    """Write the trajectory `solution.q` (ns, nbody, 3) of `model` as an animation to `path`.

    One frame per `every`-th sample (ceil(ns / every) frames) at `fps` frames/s; `.gif` uses
    Pillow, `.mp4` needs ffmpeg on the PATH (RuntimeError otherwise). `draw_options` go to
    `draw_model`. Returns the path (pathlib.Path).
    """
    from matplotlib import animation
    from matplotlib.figure import Figure

    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    elif suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise RuntimeError("writing .mp4 needs ffmpeg on the PATH: install ffmpeg (e.g. apt install ffmpeg, conda install ffmpeg) or write a .gif")
        writer = animation.FFMpegWriter(fps=fps)
    else:
        raise ValueError(f"unsupported animation format {path.suffix!r}: use .gif (Pillow) or .mp4 (ffmpeg)")
    t, q = np.asarray(solution.t), np.asarray(solution.q)
    if q.ndim != 3:
        raise ValueError(f"animate needs one trajectory q (ns, nbody, 3), got shape {q.shape}; index a batched solution first")
    frames = range(0, len(t), every)
    xlim, ylim = _limits(model, q[::every])
    fig = Figure(dpi=dpi)  # not pyplot: writing a file opens no window and keeps the backend
    ax = fig.subplots()

    def frame(k):
        ax.clear()
        draw_model(model, q[k], ax=ax, **draw_options)
        ax.set_xlim(xlim)
        ax.set_ylim(ylim)
        ax.set_title(f"t = {t[k]:.3f} s")

    path.parent.mkdir(parents=True, exist_ok=True)
    animation.FuncAnimation(fig, frame, frames=frames, repeat=False).save(path, writer=writer)
    return path


def _series(solution, name, quantity, degrees, model):
    """(values (ns,), unit) of one time series of `solution` (see `plot_timeseries`)."""
    if name in solution.body_names:
        base = quantity.removesuffix("_ddot").removesuffix("_dot")
        if base not in _COMPONENTS:
            raise ValueError(f"unknown body quantity {quantity!r}: use x, y, phi with optional _dot or _ddot")
        field, per = _DERIVATIVE[quantity[len(base):]]
        values = np.asarray(getattr(solution, field))[:, solution.body_names.index(name), _COMPONENTS[base]]
        if base == "phi":
            return (np.degrees(values), "deg" + per) if degrees else (values, "rad" + per)
        return values, "m" + per
    if name in solution.driver_names and quantity == "reaction":
        values = np.asarray(solution.driver_reactions)[:, solution.driver_names.index(name)]
        return values, driver_unit(model, name).replace("_or_", " or ").replace("Nm", "N m")
    if name in solution.reaction_names:
        comp, side = quantity[:2], quantity[2:]
        if comp not in _REACTION or side not in ("_i", "_j"):
            raise ValueError(f"unknown reaction quantity {quantity!r}: use Fx_i, Fy_i, Tz_i, Fx_j, Fy_j or Tz_j (on the constraint's first or second body)")
        k, unit = _REACTION[comp]
        return np.asarray(solution.reactions)[:, solution.reaction_names.index(name), int(side == "_j"), k], unit
    raise ValueError(f"unknown name {name!r}: bodies are {list(solution.body_names)}, constraints {list(solution.reaction_names)}")


def plot_timeseries(solution, coordinates, ax=None, *, degrees=False, model=None):
    """Plot time series of `solution` against t (s), units in the labels.

    `coordinates`: a list of `(name, quantity)`:
    - a body and `x`, `y` (m), `phi` (rad, or deg with `degrees=True`), with `_dot` or `_ddot`
      for rates (m/s, rad/s, m/s^2, ...);
    - a constraint of `solution.reaction_names` and `Fx_i`, `Fy_i` (N), `Tz_i` (N m), or `_j`:
      its reaction on its first (i) or second (j) body, global frame;
    - a driver and `reaction` (N m for angle drivers, N otherwise; pass `model` for the unit).

    Returns the Axes; each line is labelled `name.quantity (unit)`, the y axis likewise for one
    series, else `value (units)`.
    """
    plt = _pyplot()
    if ax is None:
        ax = plt.subplots()[1]
    t = np.asarray(solution.t)
    units, labels = [], []
    for name, quantity in coordinates:
        values, unit = _series(solution, name, quantity, degrees, model)
        labels.append(f"{name}.{quantity} ({unit})")
        ax.plot(t, values, label=labels[-1])
        units.append(unit)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(labels[0] if len(labels) == 1 else f"value ({', '.join(dict.fromkeys(units))})")
    ax.legend(fontsize=8)
    return ax


def plot_stride(curves, reference_mean=None, reference_sd=None, *, label="", unit="", ax=None, reference_label="reference"):
    """Stride-normalised curves against 0-100 % of the stride, with an optional reference band.

    `curves`: (n_strides, n) or (n,) samples evenly spaced over one stride (heel strike to heel
    strike), drawn thin with their mean bold; `reference_mean`, `reference_sd`: (m,) on their
    own even 0-100 % grid, drawn as the mean and a +-1 SD band. `label`, `unit` name the y axis.
    Returns the Axes.
    """
    plt = _pyplot()
    if ax is None:
        ax = plt.subplots()[1]
    curves = np.atleast_2d(np.asarray(curves, float))
    pct = np.linspace(0.0, 100.0, curves.shape[1])
    if reference_mean is not None:
        mean = np.asarray(reference_mean, float)
        ref_pct = np.linspace(0.0, 100.0, mean.size)
        if reference_sd is not None:
            sd = np.asarray(reference_sd, float)
            ax.fill_between(ref_pct, mean - sd, mean + sd, color="0.8", label=f"{reference_label} +- 1 SD")
        ax.plot(ref_pct, mean, color="0.4", lw=1.5, ls="--", label=reference_label)
    for curve in curves if len(curves) > 1 else ():
        ax.plot(pct, curve, color="C0", lw=0.6, alpha=0.5)
    ax.plot(pct, curves.mean(0), color="C0", lw=2, label=f"{label or 'curve'} (mean of {len(curves)})" if len(curves) > 1 else label or "curve")
    ax.set_xlim(0.0, 100.0)
    ax.set_xlabel("stride (%)")
    ax.set_ylabel(f"{label} ({unit})" if unit else label)
    ax.legend(fontsize=8)
    return ax
