"""C3D through the optional ezc3d: a small file written by the test, and the missing-extra message."""

import sys

import numpy as np
import pytest

from jaxmbd import datasets as ds


def test_missing_ezc3d_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ezc3d", None)  # import ezc3d now raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'jaxmbd\[c3d\]'"):
        ds.read_c3d(tmp_path / "x.c3d")


def _write_c3d(path, units="mm"):
    ezc3d = pytest.importorskip("ezc3d")
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("RHEE", "RTOE")
    c["parameters"]["POINT"]["UNITS"]["value"] = [units]
    pts = np.ones((4, 2, 6))
    pts[0, 0] = np.arange(6) * 10.0
    pts[1, 1] = 1000.0
    pts[:3, 1, 2] = np.nan  # RTOE missing in frame 2
    c["data"]["points"] = pts
    c["parameters"]["ANALOG"]["RATE"]["value"] = [1000]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = ("Fz", "Mx")
    c["parameters"]["ANALOG"]["UNITS"]["value"] = ["N", "Nmm"]
    c["data"]["analogs"] = np.arange(120.0).reshape(1, 2, 60)
    c.write(str(path))
    return path


def test_read_c3d_markers_and_analogs(tmp_path):
    m = ds.read_c3d(_write_c3d(tmp_path / "walk.c3d"))
    assert isinstance(m, ds.MarkerTrajectory)
    assert m.names == ("RHEE", "RTOE") and m.rate == 100.0 and m.positions.shape == (6, 2, 3)
    np.testing.assert_allclose(m.time, np.arange(6) / 100)
    np.testing.assert_allclose(m.marker("RHEE")[:, 0], np.arange(6) * 0.01)  # mm -> m
    assert np.isnan(m.marker("RTOE")[2]).all() and m.missing.sum() == 1
    np.testing.assert_allclose(m.marker("RTOE")[0], [0.001, 1.0, 0.001])
    a = m.analog
    assert a.columns == ("Fz", "Mx") and a.units == ("N", "Nmm") and a.rate == 1000.0
    assert a.data.shape == (60, 2)
    np.testing.assert_allclose(a.column("Mx")[:3], [60, 61, 62])
    np.testing.assert_allclose(a.time[:2], [0, 0.001])


def test_read_c3d_bad_files(tmp_path):
    pytest.importorskip("ezc3d")
    with pytest.raises(ds.DataFormatError, match="POINT:UNITS"):
        ds.read_c3d(_write_c3d(tmp_path / "in.c3d", units="in"))
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(b"not a c3d file" * 20)
    with pytest.raises(ds.DataFormatError, match="bad.c3d"):
        ds.read_c3d(bad)
    with pytest.raises(FileNotFoundError):
        ds.read_c3d(tmp_path / "absent.c3d")
