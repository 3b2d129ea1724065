"""The example notebooks execute, and the documentation builds with warnings as errors.

Both skip with the reason when their tools (nbclient and ipykernel; mkdocs and mkdocstrings,
the `docs` extra) are not installed.
"""

import os
import shutil
import subprocess
import sys

import pytest

from helpers.paths import ROOT
NOTEBOOKS = sorted((ROOT / "docs" / "examples").glob("*.ipynb"))
CELL_TIMEOUT_S = 120  # per cell; each notebook takes under 30 s on 2 idle cores


def test_every_notebook_is_listed():
    index = (ROOT / "docs" / "examples" / "index.md").read_text()
    assert NOTEBOOKS and all(nb.name in index for nb in NOTEBOOKS)


@pytest.fixture(scope="module")
def kernel(tmp_path_factory):
    """Name of a kernelspec that runs this interpreter (written into a temporary JUPYTER_PATH)."""
    pytest.importorskip("nbformat", reason="notebook tests need nbformat, nbclient and ipykernel (pip install -e '.[docs]')")
    pytest.importorskip("nbclient", reason="notebook tests need nbclient (pip install -e '.[docs]')")
    kernelspec = pytest.importorskip("ipykernel.kernelspec", reason="notebook tests need ipykernel (pip install -e '.[docs]')")
    root = tmp_path_factory.mktemp("jupyter")
    kernelspec.write_kernel_spec(path=str(root / "kernels" / "jaxmbd-tests"))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("JUPYTER_PATH", str(root))
        mp.setenv("MPLBACKEND", "Agg")
        mp.setenv("JAX_PLATFORMS", "cpu")
        yield "jaxmbd-tests"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[nb.stem for nb in NOTEBOOKS])
def test_notebook_executes(path, kernel):
    import nbclient
    import nbformat

    book = nbformat.read(path, as_version=4)
    assert all(not cell.get("outputs") for cell in book.cells if cell.cell_type == "code"), "commit notebooks without outputs"
    client = nbclient.NotebookClient(book, timeout=CELL_TIMEOUT_S, kernel_name=kernel,
                                     resources={"metadata": {"path": str(path.parent)}})  # fmt: skip
    client.execute()


def test_docs_build_strict(tmp_path):
    pytest.importorskip("mkdocs", reason="the docs build needs mkdocs (pip install -e '.[docs]')")
    pytest.importorskip("mkdocstrings_handlers.python", reason="the docs build needs mkdocstrings[python] (pip install -e '.[docs]')")
    pytest.importorskip("material", reason="the docs theme needs mkdocs-material (pip install -e '.[docs]')")
    mkdocs = shutil.which("mkdocs", path=os.path.dirname(sys.executable)) or shutil.which("mkdocs")
    command = [mkdocs] if mkdocs else [sys.executable, "-m", "mkdocs"]
    run = subprocess.run([*command, "build", "--strict", "--site-dir", str(tmp_path / "site")], cwd=ROOT, check=False,
                         capture_output=True, text=True, timeout=300, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert (tmp_path / "site" / "api" / "engine" / "index.html").is_file()
