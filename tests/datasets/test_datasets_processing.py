"""Processing: zero-lag Butterworth, resampling, gait events, strides, normalisation, CoP mask."""

import numpy as np
import pytest

from jaxmbd import datasets as ds

RATE = 600.0


def test_lowpass_passes_slow_kills_fast_without_lag():
    t = np.arange(0, 2, 1 / RATE)
    slow = np.sin(2 * np.pi * 1.0 * t)
    fast = 0.5 * np.sin(2 * np.pi * 60.0 * t)
    y = ds.lowpass(slow + fast, RATE, cutoff=6.0, order=4)
    mid = slice(300, -300)  # away from the edge transients
    assert np.max(np.abs(y[mid] - slow[mid])) < 1e-3  # no phase lag: the slow wave is reproduced in place
    # at the cut-off the double pass gives -6 dB (gain 1/2)
    at = np.sin(2 * np.pi * 6.0 * t)
    g = np.max(np.abs(ds.lowpass(at, RATE, 6.0)[300:-300]))
    assert g == pytest.approx(0.5, abs=0.02)


def test_lowpass_multichannel_shape_and_parameters():
    x = np.random.default_rng(0).normal(size=(400, 3, 2))
    assert ds.lowpass(x, 100.0, 10.0, order=2).shape == x.shape
    with pytest.raises(ValueError, match="Nyquist"):
        ds.lowpass(x, 100.0, 60.0)
    with pytest.raises(ValueError, match="too short"):
        ds.lowpass(x[:10], 100.0, 10.0)


def test_lowpass_nan_policies():
    t = np.arange(0, 1, 1 / 100)
    x = np.stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * t)], axis=1)
    x[40:45, 1] = np.nan
    with pytest.raises(ValueError, match="NaN in column 1 at sample 40"):
        ds.lowpass(x, 100.0, 6.0)
    filled = ds.lowpass(x, 100.0, 6.0, nan="interpolate")
    assert not np.isnan(filled).any()
    np.testing.assert_allclose(filled[40:45, 1], np.cos(2 * np.pi * t[40:45]), atol=0.05)
    kept = ds.lowpass(x, 100.0, 6.0, nan="keep")
    assert np.isnan(kept[40:45, 1]).all() and not np.isnan(kept[:40]).any()
    x[0, 0] = np.nan
    with pytest.raises(ValueError, match="start or end"):
        ds.lowpass(x, 100.0, 6.0, nan="interpolate")


def test_resample_linear_and_cubic():
    t = np.linspace(0, 1, 11)
    y = np.stack([t**2, 2 * t], axis=1)
    tn = np.linspace(0, 1, 101)
    lin = ds.resample(t, y, tn)
    np.testing.assert_allclose(lin[:, 1], 2 * tn, atol=1e-12)
    cub = ds.resample(t, y, tn, kind="cubic")
    np.testing.assert_allclose(cub[:, 0], tn**2, atol=1e-12)  # a not-a-knot cubic is exact on quadratics
    yn = y.copy()
    yn[5, 0] = np.nan
    out = ds.resample(t, yn, tn)
    assert np.isnan(out[(tn > 0.4) & (tn < 0.6), 0]).all()
    assert not np.isnan(out[(tn < 0.39) | (tn > 0.61), 0]).any()
    with pytest.raises(ValueError, match="NaN"):
        ds.resample(t, yn, tn, kind="cubic")
    with pytest.raises(ValueError, match="leaves the data range"):
        ds.resample(t, y, [1.5])


def test_time_grids():
    np.testing.assert_allclose(ds.time_grid(0.0, 1.0, 4), [0, 0.25, 0.5, 0.75, 1.0])
    g = ds.common_time_grid(np.linspace(0, 2.5, 151), np.linspace(0.1, 3, 30), rate=100)
    assert g[0] == pytest.approx(0.1) and g[-1] == pytest.approx(2.5) and len(g) == 241


def _walking_force(rate=1000.0):
    """Synthetic vertical force: stance 0.2-0.8 s and 1.4-2.0 s (600 N), a 5 ms spike at 1.1 s,
    a 20 ms dropout at 0.5 s, and a contact under way at the start (until 0.05 s)."""
    t = np.arange(0, 2.2, 1 / rate)
    f = np.zeros_like(t)
    for a, b in [(0.2, 0.8), (1.4, 2.0)]:
        f[(t >= a) & (t <= b)] = 600.0
    f[t < 0.05] = 300.0
    f[(t >= 1.1) & (t < 1.105)] = 100.0
    f[(t >= 0.5) & (t < 0.52)] = 0.0
    return t, f


def test_gait_events_threshold_min_duration_and_edges():
    t, f = _walking_force()
    ev = ds.gait_events(t, f, threshold=20.0, min_duration=0.1)
    assert isinstance(ev, ds.GaitEvents)
    # the edge contact (0-0.05 s) is kept although short: its length is unknown
    np.testing.assert_allclose(ev.toe_offs, [0.05, 0.8, 2.0], atol=1.5e-3)
    np.testing.assert_allclose(ev.heel_strikes, [0.2, 1.4], atol=1.5e-3)
    ev0 = ds.gait_events(t, f, min_duration=0.0)
    assert len(ev0.heel_strikes) == 4  # the spike and the dropout now count


def test_gait_events_interpolate_between_samples():
    t = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    f = np.array([0.0, 10.0, 30.0, 100.0, 30.0, 10.0, 0.0])
    ev = ds.gait_events(t, f, threshold=20.0, min_duration=0.0)
    np.testing.assert_allclose(ev.heel_strikes, [0.15])
    np.testing.assert_allclose(ev.toe_offs, [0.45])
    ev = ds.gait_events(t, f, threshold=20.0, min_duration=0.0, interpolate=False)
    np.testing.assert_allclose(ev.heel_strikes, [0.2])
    np.testing.assert_allclose(ev.toe_offs, [0.5])
    with pytest.raises(ValueError, match="NaN"):
        ds.gait_events(t, np.where(t == 0.3, np.nan, f))


def test_strides_cut_and_normalise():
    t = np.linspace(0, 3, 301)
    y = np.stack([np.sin(2 * np.pi * t), t], axis=1)
    hs = [0.5, 1.5, 2.5]
    assert ds.strides(hs) == [(0.5, 1.5), (1.5, 2.5)]
    cut = ds.cut_strides(t, y, hs)
    assert len(cut) == 2 and cut[0][0][0] == pytest.approx(0.5) and cut[0][0][-1] == pytest.approx(1.5)
    pct, cyc = ds.normalise_strides(t, y, hs, n_points=51)
    assert pct[0] == 0 and pct[-1] == 100 and cyc.shape == (2, 51, 2)
    np.testing.assert_allclose(cyc[0, :, 1], np.linspace(0.5, 1.5, 51), atol=1e-12)
    np.testing.assert_allclose(cyc[0, :, 0], cyc[1, :, 0], atol=2e-3)  # a periodic signal repeats
    one = ds.normalise_stride(t, y[:, 0], 0.5, 1.5, 101, kind="cubic")
    assert one.shape == (101,)
    assert ds.normalise_strides(t, y, [1.0])[1].shape == (0, 101, 2)


def test_mask_cop():
    cop = np.array([[0.1, 0.0], [0.2, 0.0], [0.3, 0.0]])
    fy = np.array([5.0, 25.0, -30.0])
    out = ds.mask_cop(cop, fy, threshold=20.0)
    assert np.isnan(out[0]).all() and not np.isnan(out[1:]).any()
    assert not np.isnan(cop).any()  # the input is not modified
    assert np.isnan(ds.mask_cop([1.0, 2.0], [np.nan, 50.0]))[0]
    with pytest.raises(ValueError):
        ds.mask_cop(cop, fy[:2])
