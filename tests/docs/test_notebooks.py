"""The example notebooks execute (slow set; by default their code parses and every jaxmbd name
they use exists), and the documentation builds with warnings as errors.

Both skip with the reason when their tools (nbclient and ipykernel; mkdocs and mkdocstrings,
the `docs` extra) are not installed.
"""

import ast
import importlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys

import pytest

from helpers.paths import ROOT

NOTEBOOKS = sorted((ROOT / "docs" / "examples").glob("*.ipynb"))
CELL_TIMEOUT_S = 120  # per cell; each notebook takes under 30 s on 2 idle cores


def _project_names(source):
    """The jaxmbd names a notebook's code imports and the attribute chains it reads from them,
    as (dotted name, object or None when it does not exist)."""
    tree = ast.parse(source)
    bound = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "jaxmbd":
                    local = alias.asname or "jaxmbd"
                    bound[local] = importlib.import_module(alias.name if alias.asname else "jaxmbd")
                    yield alias.name, bound[local]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "jaxmbd":
            module = importlib.import_module(node.module)
            for alias in node.names:
                obj = getattr(module, alias.name, None)
                if obj is None and importlib.util.find_spec(f"{node.module}.{alias.name}") is not None:
                    obj = importlib.import_module(f"{node.module}.{alias.name}")
                bound[alias.asname or alias.name] = obj
                yield f"{node.module}.{alias.name}", obj
    for node in ast.walk(tree):
        chain = []
        while isinstance(node, ast.Attribute):
            chain.append(node.attr)
            node = node.value
        if isinstance(node, ast.Name) and node.id in bound and chain:
            obj = bound[node.id]
            for attr in reversed(chain):
                obj = getattr(obj, attr, None)
            yield ".".join([node.id, *reversed(chain)]), obj


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[nb.stem for nb in NOTEBOOKS])
def test_notebook_uses_only_existing_project_names(path):
    """Every jaxmbd name a notebook imports or reads (`jaxmbd.models.four_bar`, `plotting.animate`)
    exists, and every code cell parses: the cheap form of `test_notebook_executes`."""
    book = json.loads(path.read_text())
    source = "\n".join("".join(cell["source"]) for cell in book["cells"] if cell["cell_type"] == "code")
    names = list(_project_names(source))
    assert names, f"{path.name} uses no jaxmbd name"
    missing = [name for name, obj in names if obj is None]
    assert not missing, f"{path.name} uses names that do not exist: {missing}"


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


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[nb.stem for nb in NOTEBOOKS])
def test_notebook_executes(path, kernel):
    """Each notebook in a fresh kernel (compiling everything again: about 30 s each on 2 idle
    cores). The default run keeps the cheap form, `test_notebook_uses_only_existing_project_names`
    (every cell parses, every jaxmbd name used exists); what each notebook computes is checked by
    its layer's tests (sweeps, the swing fit, plotting, gradients and vmap, the knee-link lock,
    OpenSim inverse dynamics)."""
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
