"""Packaging: the import names, the wheel's contents and the shipped data files."""

import pathlib
import subprocess
import sys
import zipfile

import pytest

from helpers.paths import ROOT

FIND_SPECS = """
import importlib.util, json
print(json.dumps({n: getattr(importlib.util.find_spec(n), "origin", None) for n in ("fitting", "datasets")}))
import jaxmbd.fitting, jaxmbd.datasets
"""


def test_subpackages_import_under_jaxmbd_and_nothing_top_level(tmp_path):
    # Run outside the source tree, so that only the installed project is seen.
    out = subprocess.run([sys.executable, "-c", FIND_SPECS], check=True, capture_output=True, text=True, cwd=tmp_path)
    for name, origin in __import__("json").loads(out.stdout).items():
        # A Hugging Face `datasets` may be installed; this project must not provide or shadow it.
        assert origin is None or ROOT not in pathlib.Path(origin).parents, f"top-level {name!r} from {origin}"


def test_wheel_holds_only_the_jaxmbd_package(tmp_path):
    cmd = [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-w", str(tmp_path), "-q"]
    result = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path)
    if result.returncode and ("connection" in result.stderr.lower() or "network" in result.stderr.lower()):
        pytest.skip("building a wheel needs setuptools from the package index, which is unreachable")
    assert result.returncode == 0, result.stderr
    (wheel,) = tmp_path.glob("jaxmbd-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")} == {"jaxmbd"}
    for required in ["jaxmbd/fitting/__init__.py", "jaxmbd/datasets/__init__.py", "jaxmbd/models/double-pendulum.toml"]:
        assert required in names, required
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert "jaxmbd = jaxmbd.cli:main" in zipfile.ZipFile(wheel).read(entry_points).decode()
