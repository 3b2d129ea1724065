"""The shape of the code: one-way layers, no import circles, no global side effects on import.

Imports are read with `ast` from the source files (nothing is imported to build the graph):
module-level and function-level imports count alike, imports under `if TYPE_CHECKING:` do not.
Layers, lowest first (docs/architecture.md): engine (`jaxmbd/` but the two below) -> data
readers (`jaxmbd.datasets`, source `datasets/`) -> biomechanics (`jaxmbd.biomech`) -> fitting
and sweeps (`jaxmbd.fitting`, source `fitting/`) -> command line (`CLI_MODULES`). A module may
import its own layer and the layers below; command-line modules may import each other.
"""

import ast
import json
import pathlib
import subprocess
import sys
import textwrap
import tomllib


from helpers.paths import ROOT
LAYERS = ("engine", "datasets", "biomech", "fitting", "cli")
CLI_MODULES = frozenset({"jaxmbd.cli", "jaxmbd.__main__", "jaxmbd.biomech.cli", "jaxmbd.fitting.cli", "jaxmbd.fitting.sweep.cli"})


def _source_roots() -> dict[str, pathlib.Path]:
    """Installed package name -> source folder, from pyproject's `package-dir` (the jaxmbd
    packages whose folder is not under another one's: jaxmbd, jaxmbd.fitting, jaxmbd.datasets)."""
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    return {name: ROOT / folder for name, folder in setuptools["package-dir"].items()}


def _modules() -> dict[str, pathlib.Path]:
    """Every module of the project by its installed dotted name."""
    roots = _source_roots()
    folders = {folder.resolve() for folder in roots.values()}
    modules = {}
    for package, folder in roots.items():
        for path in sorted(folder.rglob("*.py")):
            # a folder mapped to another package (jaxmbd/ does not hold fitting/, but be safe)
            if any(p.resolve() in folders and p.resolve() != folder.resolve() for p in path.parents):
                continue
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join([package, *parts])] = path
    return modules


MODULES = _modules()


def layer(module: str) -> int:
    """Index in LAYERS of a project module."""
    if module in CLI_MODULES:
        return LAYERS.index("cli")
    for name in ("fitting", "biomech", "datasets"):
        if module == f"jaxmbd.{name}" or module.startswith(f"jaxmbd.{name}."):
            return LAYERS.index(name)
    return LAYERS.index("engine")


def _type_checking_only(node, parents) -> bool:
    """Whether an import sits in the body of an `if TYPE_CHECKING:` (or `typing.TYPE_CHECKING`)."""
    child = node
    for parent in parents:
        if isinstance(parent, ast.If) and child in parent.body:
            test = parent.test
            if (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"):
                return True
        child = parent
    return False


def _walk(tree):
    """(node, ancestors nearest first) for every node."""
    stack = [(tree, ())]
    while stack:
        node, parents = stack.pop()
        yield node, parents
        for child in ast.iter_child_nodes(node):
            stack.append((child, (node, *parents)))


def _statements(module: str):
    """(node, the module it imports from, the names it imports) of every import statement in
    `module` outside `if TYPE_CHECKING:`, relative imports resolved: `import a.b` gives
    ("a.b", []), `from a import b, c` gives ("a", ["b", "c"])."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    return _statements_in(ast.parse(path.read_text(), str(path)), package)


def _statements_in(tree, package: str):
    """`_statements` of a parsed module of `package`."""
    for node, parents in _walk(tree):
        if not isinstance(node, (ast.Import, ast.ImportFrom)) or _type_checking_only(node, parents):
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node, alias.name, []
            continue
        if node.level:
            parts = package.split(".")
            source = ".".join(parts[: len(parts) - (node.level - 1)] + ([node.module] if node.module else []))
        else:
            source = node.module or ""
        yield node, source, [alias.name for alias in node.names]


def imports(module: str) -> list[tuple[str, int, str]]:
    """(imported module, line, statement as written) of every import in `module` that names a
    project module: `from a.b import c` counts as a.b.c when that is a module, else as a.b."""
    found = []
    for node, source, names in _statements(module):
        targets = [f"{source}.{n}" if f"{source}.{n}" in MODULES else source for n in names] or [source]
        for target in targets:
            while target not in MODULES and "." in target:  # `import jaxmbd.x.y` -> the module it names
                target = target.rpartition(".")[0]
            if target in MODULES and target != module and (target, node.lineno) not in {(t, n) for t, n, _ in found}:
                found.append((target, node.lineno, ast.unparse(node)))
    return found


GRAPH = {module: imports(module) for module in MODULES}


def _where(module, line, statement):
    return f"{MODULES[module].relative_to(ROOT)}:{line} `{statement}`"


def test_modules_found():
    """The walk sees the three source trees and the layer of every kind of module."""
    for name in ("jaxmbd", "jaxmbd._model", "jaxmbd.datasets.trc", "jaxmbd.biomech.sagittal", "jaxmbd.fitting.sweep", "jaxmbd.fitting.cli"):
        assert name in MODULES, name
    assert {layer(m) for m in MODULES} == set(range(len(LAYERS)))
    assert CLI_MODULES <= MODULES.keys(), CLI_MODULES - MODULES.keys()


def test_layers_import_downward_only():
    """No module imports a higher layer (the command line is the top; only it imports itself)."""
    upward = [
        f"{_where(module, line, statement)}: {LAYERS[layer(module)]} {module} imports {LAYERS[layer(target)]} {target}"
        for module, edges in GRAPH.items()
        for target, line, statement in edges
        if layer(target) > layer(module)
    ]
    assert not upward, "imports against the layers:\n" + "\n".join(upward)


def _circles():
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, on_stack, stack, components = {}, {}, set(), [], []
    for start in MODULES:
        if start in index:
            continue
        work = [(start, iter(GRAPH[start]))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, edges = work[-1]
            for target, _, _ in edges:
                if target not in index:
                    index[target] = low[target] = len(index)
                    stack.append(target)
                    on_stack.add(target)
                    work.append((target, iter(GRAPH[target])))
                    break
                if target in on_stack:
                    low[node] = min(low[node], index[target])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = set()
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.add(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        components.append(component)
    return components


def _shortest_circle(component):
    """One shortest circle through the first module of a component: [(module, line, statement)]."""
    start = min(component)
    paths = {start: []}
    frontier = [start]
    while frontier:
        following = []
        for module in frontier:
            for target, line, statement in GRAPH[module]:
                step = paths[module] + [(module, line, statement)]
                if target == start:
                    return step
                if target in component and target not in paths:
                    paths[target] = step
                    following.append(target)
        frontier = following
    raise AssertionError(f"no circle through {start}")  # a component always has one


def test_no_import_circles():
    """No two project modules reach each other by imports, at module level or in a function."""
    report = []
    for component in _circles():
        circle = _shortest_circle(component)
        report.append(f"import circle ({len(component)} modules involved): " + " -> ".join([m for m, _, _ in circle] + [circle[0][0]]))
        report += [f"  {_where(m, line, statement)}" for m, line, statement in circle]
    assert not report, "\n".join(report)


def test_circle_detection_sees_function_level_imports():
    """The graph holds imports inside functions (they close circles as module-level ones do)."""
    assert "jaxmbd.fitting.sweep.optimize" in {t for t, _, _ in GRAPH["jaxmbd.fitting.sweep.cli"]}  # inside run()


SWEEP = "jaxmbd.fitting.sweep"


def _sweep_modules():
    return [m for m in MODULES if m == SWEEP or m.startswith(SWEEP + ".")]


def test_sweep_config_is_read_by_the_command_line_only():
    """In the sweep package only the command line reads config files: the library modules take
    what `config` read, so the reader may import them and no circle can close through it."""
    readers = [_where(m, line, code) for m in _sweep_modules() for t, line, code in GRAPH[m]
               if t == f"{SWEEP}.config" and m != f"{SWEEP}.cli"]
    assert not readers, "sweep modules importing the config reader:\n" + "\n".join(readers)


def test_sweep_modules_import_public_names_of_each_other():
    """A sweep module imports no `_private` name of another project module."""
    found = []
    for module in _sweep_modules():
        for node, source, names in _statements(module):
            if source.startswith("jaxmbd") and any(n.startswith("_") for n in names):
                found.append(_where(module, node.lineno, ast.unparse(node)))
    assert not found, "private names imported across modules:\n" + "\n".join(found)


def _is_private_engine_name(name: str) -> bool:
    """Whether a dotted name is a private engine module or name: `jaxmbd._<anything>` at any
    depth (such as `jaxmbd._constraints.distance`), not the data, biomechanics or fitting layers."""
    parts = name.split(".")
    engine = parts[0] == "jaxmbd" and (len(parts) == 1 or parts[1] not in ("datasets", "biomech", "fitting"))
    return engine and any(p.startswith("_") and not p.startswith("__") for p in parts[1:])


def _private_engine_uses(tree, package: str) -> list[tuple[int, str]]:
    """(line, code) of every import of a private engine module or name in a parsed module of
    `package`, and of every attribute path `jaxmbd._x...` it spells out."""
    found = {}
    for node, source, names in _statements_in(tree, package):
        if any(_is_private_engine_name(n) for n in [source, *(f"{source}.{n}" for n in names)]):
            found.setdefault(node.lineno, ast.unparse(node))
    for node, _ in _walk(tree):
        if isinstance(node, ast.Attribute) and _is_private_engine_name(ast.unparse(node)):
            found.setdefault(node.lineno, ast.unparse(node))
    return sorted(found.items())


def _private_engine_imports():
    """`_private_engine_uses` of every module of `jaxmbd.fitting`, as "file:line: code"."""
    found = []
    for module, path in MODULES.items():
        if module.startswith("jaxmbd.fitting"):
            package = module if path.name == "__init__.py" else module.rpartition(".")[0]
            tree = ast.parse(path.read_text(), str(path))
            found += [_where(module, line, code) for line, code in _private_engine_uses(tree, package)]
    return found


def test_fitting_uses_public_engine_names_only():
    """Sweeps, fits and design optimisation reach the engine through its public names only."""
    found = _private_engine_imports()
    assert not found, "fitting imports private engine names:\n" + "\n".join(found)


def test_private_engine_import_detection():
    """The check above flags private engine imports at any depth, relative ones and spelled-out
    attribute paths, and passes public engine names and the fitting layer's own modules."""
    code = textwrap.dedent("""
        from jaxmbd._svd import svd_jacobi
        import jaxmbd._constraints.distance
        from ... import _system
        x = jaxmbd._integrate._simulate
        from jaxmbd import simulate, State
        from jaxmbd.fitting._private import helper
        from ._own import thing
        y = jaxmbd.models.pendulum
        v = jaxmbd.__version__
    """)
    flagged = [line for line, _ in _private_engine_uses(ast.parse(code), "jaxmbd.fitting.problems")]
    assert flagged == [2, 3, 4, 5]


def _run_clean(code: str) -> dict:
    """Run `code` in a fresh interpreter (the test process has JAX configured already); it
    prints one JSON object last."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-4000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_changes_no_global_setting():
    """Importing the packages (and every other module but `__main__`) changes no `jax.config`
    value, no matplotlib backend, and starts no JAX computation: `use_synchronous_cpu_dispatch`
    can still take effect after `import jaxmbd`."""
    modules = sorted(m for m in MODULES if m != "jaxmbd.__main__")
    result = _run_clean(
        f"""
        import importlib, json
        import jax, matplotlib
        matplotlib.use("svg")  # a backend nobody picks by accident, so a switch shows
        before = {{k: repr(v) for k, v in jax.config.values.items()}}
        import jaxmbd, jaxmbd.fitting, jaxmbd.biomech, jaxmbd.datasets
        for name in {modules!r}:
            importlib.import_module(name)
        after = {{k: repr(v) for k, v in jax.config.values.items()}}
        from jax._src import xla_bridge  # private, for this check only
        print(json.dumps({{
            "changed": {{k: [before.get(k), after.get(k)] for k in before.keys() | after.keys() if before.get(k) != after.get(k)}},
            "async": jax.config.values["jax_cpu_enable_async_dispatch"],
            "x64": jax.config.values["jax_enable_x64"],
            "backend": matplotlib.get_backend(),
            "started": getattr(xla_bridge, "backends_are_initialized", lambda: False)(),
        }}))
        """
    )
    assert result["changed"] == {}, f"jax.config changed on import: {result['changed']}"
    assert result["async"] is True and result["x64"] is False
    assert result["backend"] == "svg"
    assert not result["started"], "a module computes with JAX at import (a module-level array?)"


def test_synchronous_cpu_dispatch_is_a_call():
    result = _run_clean(
        """
        import json, warnings
        import jax, jaxmbd
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            jaxmbd.use_synchronous_cpu_dispatch()  # before the first computation: no warning
        sync = jax.config.values["jax_cpu_enable_async_dispatch"]
        jax.numpy.zeros(2).block_until_ready()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            jaxmbd.use_synchronous_cpu_dispatch(False)
        print(json.dumps({"sync": sync, "after": jax.config.values["jax_cpu_enable_async_dispatch"], "warned": [str(w.message) for w in caught]}))
        """
    )
    assert result["sync"] is False and result["after"] is True
    assert len(result["warned"]) == 1 and "before the first JAX computation" in result["warned"][0]


def test_plots_of_fits_and_sweeps_keep_the_backend(tmp_path):
    """The file-writing plots (sweep maps, Pareto, parallel coordinates; fit loss and
    correlation; swing fit; inverse-dynamics panels; animation) leave the backend as chosen."""
    result = _run_clean(
        f"""
        import json, pathlib, types
        import matplotlib
        matplotlib.use("svg")
        import numpy as np
        import jaxmbd
        from jaxmbd import plotting
        from jaxmbd.biomech.cli import plot_panels
        from jaxmbd.fitting import result
        from jaxmbd.fitting.sweep import plots as sweep_plots
        from jaxmbd.fitting.problems import knee_swing

        out = pathlib.Path({str(tmp_path)!r})
        g = np.meshgrid(np.linspace(0, 1, 3), np.linspace(0, 1, 3))
        table = {{"a": g[0].ravel(), "b": g[1].ravel(), "m1": g[0].ravel() ** 2, "m2": 1 - g[1].ravel(), "status": np.zeros(9, int)}}
        table["status"][4] = 1
        sweep_plots.plot_map(table, {{}}, "a", "b", "m1", out / "map.png")
        front = sweep_plots.plot_pareto(table, {{}}, ["m1", "m2"], ["min", "min"], out / "pareto.png")
        sweep_plots.plot_parallel(table, {{}}, ["a", "b", "m1"], out / "parallel.png", highlight=front)
        fit = types.SimpleNamespace(history=[{{"iteration": i, "loss": 10.0 ** -i}} for i in range(4)], status="converged",
                                    names=["p", "q"], correlation=[[1.0, 0.3], [0.3, 1.0]])
        result.plot_loss(fit, out / "loss.png")
        result.plot_correlation(fit, out / "correlation.png")
        t = np.linspace(0, 0.4, 5)
        curve = {{"elapsed_s": t, "measured": t, "fitted": t, "pendulum": t}}
        knee_swing.plot_swings(types.SimpleNamespace(curves={{"train": curve, "heldout": curve}},
                                                report={{"train_rmse_deg": 1.0, "heldout_rmse_deg": 2.0}}), out / "swing.png")
        plot_panels(out / "panels.png", t, [("x", t, t), ("y", t, None)], "panels")
        model = jaxmbd.models.pendulum()
        q = np.stack([np.asarray(model.q0)] * 2)
        plotting.animate(model, types.SimpleNamespace(t=np.array([0.0, 0.1]), q=q), out / "motion.gif", dpi=30)
        print(json.dumps({{"backend": matplotlib.get_backend(), "files": sorted(p.name for p in out.iterdir())}}))
        """
    )
    assert result["backend"] == "svg"
    assert result["files"] == sorted(["map.png", "pareto.png", "parallel.png", "loss.png", "correlation.png", "swing.png", "panels.png", "motion.gif"])
