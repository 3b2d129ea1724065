"""jaxmbd.plotting: drawn geometry against closed-form joint positions, GIF frames, axis units."""

import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib import animation
from PIL import Image

import jaxmbd
from jaxmbd import plotting
from jaxmbd.models import ZOO

GROUND, CRANK, COUPLER, ROCKER = 0.4, 0.1, 0.35, 0.3  # four_bar() defaults, m


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def four_bar_points(theta):
    """Closed-form O2, A, B, O4 (2,) m of the elbow-up crank-rocker at crank angle theta (rad)."""
    o2, o4 = np.zeros(2), np.array([GROUND, 0.0])
    a = CRANK * np.array([math.cos(theta), math.sin(theta)])
    e = o4 - a
    de = np.linalg.norm(e)
    along = (COUPLER**2 - ROCKER**2 + de**2) / (2 * de)
    h = math.sqrt(COUPLER**2 - along**2)
    b = a + along * e / de + h * np.array([-e[1], e[0]]) / de  # left of A -> O4: upper branch
    return o2, a, b, o4


def assert_same_points(line, expected, tol=1e-9):
    """The vertices of a Line2D equal the expected points, in any order."""
    drawn = np.asarray(line.get_xydata())
    assert len(drawn) == len(expected)
    for p in expected:
        assert np.min(np.linalg.norm(drawn - p, axis=1)) < tol


def test_four_bar_links_and_joints_at_closed_form_points():
    model = ZOO["four-bar"]()
    kin = jaxmbd.kinematics(model, 0.1, 0.05)
    k = 2
    theta = 0.5 + 2 * math.pi * float(kin.t[k])
    o2, a, b, o4 = four_bar_points(theta)
    drawing = plotting.draw_model(model, kin.q[k])
    assert_same_points(drawing.links["crank"], [o2, a])
    assert_same_points(drawing.links["coupler"], [a, b])
    assert_same_points(drawing.links["rocker"], [b, o4])
    for name, p in {"O2": o2, "A": a, "B": b, "O4": o4}.items():
        np.testing.assert_allclose(drawing.joints[name][0].center, p, atol=1e-9)
    assert drawing.ax.get_xlabel() == "x (m)" and drawing.ax.get_ylabel() == "y (m)"


def test_knee_link_links_end_at_link_length_from_centre():
    """Each link L2..L6 of table 2 runs along its x axis with its joints at +-l/2; L1 is drawn
    from its centre to r1 (+l/2); the spring runs from d (L4, -l/2) to r1."""
    lengths = (0.082, 0.047, 0.037, 0.190, 0.014, 0.080)
    model = ZOO["knee-link-spring"]()
    q = np.asarray(model.q0)
    drawing = plotting.draw_model(model)
    ends = {}
    for i, (x, y, phi) in enumerate(q):
        half = 0.5 * lengths[i] * np.array([math.cos(phi), math.sin(phi)])
        ends[f"L{i + 1}"] = (np.array([x, y]) - half, np.array([x, y]) + half)
    assert_same_points(drawing.links["L1"], [q[0, :2], ends["L1"][1]])
    for name in ("L2", "L3", "L4", "L5", "L6"):
        assert_same_points(drawing.links[name], list(ends[name]))
    spring = np.asarray(drawing.springs["spring-damper"].get_xydata())
    np.testing.assert_allclose(spring[0], ends["L4"][0], atol=1e-9)
    np.testing.assert_allclose(spring[-1], ends["L1"][1], atol=1e-9)


def test_contact_circles_ground_line_and_force_arrows():
    """A rod hinged at the origin at -0.5 rad, length 1 m: ground contact circle at its tip
    (cos, sin)(-0.5), a circle contact with a second rod's centre, ground line at y = -0.6."""
    b = jaxmbd.ModelBuilder()
    b.body("rod", 1.0, 0.1, (0.5 * math.cos(-0.5), 0.5 * math.sin(-0.5), -0.5))
    b.body("bob", 1.0, 0.1, (1.5, 0.2, 0.3))
    b.revolute(("ground", "rod"), ((0.0, 0.0), (-0.5, 0.0)), name="hinge")
    b.ground_contact("rod", (0.5, 0.0), 0.05, 1e5, ground_height=-0.6, name="tip")
    b.circle_contact(("rod", "bob"), ((0.5, 0.0), (0.1, 0.0)), (0.05, 0.02), 1e5, name="touch")
    model = b.build()
    arrow_at, arrow = np.array([[0.2, -0.3]]), np.array([[10.0, 400.0]])
    drawing = plotting.draw_model(model, forces=(arrow_at, arrow), force_scale=1e-3)
    tip = np.array([math.cos(-0.5), math.sin(-0.5)])
    (circle,) = drawing.contacts["tip"]
    np.testing.assert_allclose(circle.center, tip, atol=1e-12)
    assert circle.radius == pytest.approx(0.05)
    on_rod, on_bob = drawing.contacts["touch"]
    np.testing.assert_allclose(on_rod.center, tip, atol=1e-12)
    np.testing.assert_allclose(on_bob.center, [1.5 + 0.1 * math.cos(0.3), 0.2 + 0.1 * math.sin(0.3)], atol=1e-12)
    assert (on_rod.radius, on_bob.radius) == (pytest.approx(0.05), pytest.approx(0.02))
    ground = [line for line in drawing.ax.lines if np.allclose(line.get_ydata(), -0.6)]
    assert len(ground) == 1 and np.min(ground[0].get_xdata()) < tip[0] < np.max(ground[0].get_xdata())
    np.testing.assert_allclose(drawing.arrows.get_offsets(), arrow_at)
    np.testing.assert_allclose(np.column_stack([drawing.arrows.U, drawing.arrows.V]), arrow)
    assert drawing.ax.get_ylim()[1] >= 0.1  # the arrow tip (0.21, 0.1) is inside the view


def test_gif_has_one_frame_per_every_sample(tmp_path):
    model = ZOO["four-bar"]()
    kin = jaxmbd.kinematics(model, 0.1, 0.01)  # 11 samples
    path = plotting.animate(model, kin, tmp_path / "four_bar.gif", fps=10, every=3)
    with Image.open(path) as gif:
        assert gif.n_frames == 4  # samples 0, 3, 6, 9


def test_animation_formats(tmp_path):
    model = ZOO["pendulum"]()
    sol = jaxmbd.simulate(model, 0.02, 0.01)
    with pytest.raises(ValueError, match="gif"):
        plotting.animate(model, sol, tmp_path / "x.avi")
    if not animation.writers.is_available("ffmpeg"):
        with pytest.raises(RuntimeError, match="ffmpeg"):
            plotting.animate(model, sol, tmp_path / "x.mp4")


def test_timeseries_units_in_labels():
    model = ZOO["four-bar"]()
    kin = jaxmbd.kinematics(model, 0.1, 0.05)
    ax = plotting.plot_timeseries(kin, [("crank", "phi"), ("rocker", "phi_dot")], degrees=True)
    assert ax.get_xlabel() == "t (s)"
    assert ax.get_ylabel() == "value (deg, deg/s)"
    np.testing.assert_allclose(ax.lines[0].get_ydata(), np.degrees(0.5 + 2 * math.pi * np.asarray(kin.t)), atol=1e-9)
    ax = plotting.plot_timeseries(kin, [("O2", "Fx_j"), ("O2", "Tz_j"), ("motor", "reaction")], model=model)
    assert ax.get_ylabel() == "value (N, N m)"
    assert [line.get_label() for line in ax.lines] == ["O2.Fx_j (N)", "O2.Tz_j (N m)", "motor.reaction (N m)"]
    ax = plotting.plot_timeseries(kin, [("coupler", "y")])
    assert ax.get_ylabel() == "coupler.y (m)"
    with pytest.raises(ValueError, match="bodies are"):
        plotting.plot_timeseries(kin, [("femur", "phi")])


def test_stride_curves_and_reference_band():
    pct = np.linspace(0, 100, 51)
    curves = np.stack([np.sin(pct / 100 * 2 * np.pi) + c for c in (0.0, 0.2)])
    mean, sd = np.zeros(11), np.full(11, 0.5)
    ax = plotting.plot_stride(curves, mean, sd, label="knee flexion", unit="deg")
    assert ax.get_xlabel() == "stride (%)" and ax.get_ylabel() == "knee flexion (deg)"
    bold = ax.lines[-1]
    np.testing.assert_allclose(bold.get_xdata(), pct)
    np.testing.assert_allclose(bold.get_ydata(), curves.mean(0))
    band = ax.collections[0].get_paths()[0].vertices
    assert band[:, 1].min() == pytest.approx(-0.5) and band[:, 1].max() == pytest.approx(0.5)
    assert band[:, 0].min() == 0.0 and band[:, 0].max() == 100.0
