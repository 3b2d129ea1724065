"""Fuzz the input readers and the command line with corrupted and valid variants of the shared files.

Every variant of the shared gait files (subject01 IK, GRF and ID storages, TRC, the `.osim` models,
the CSU trial, a C3D written from the TRC when ezc3d is installed) and of the zoo model TOML files
is read through the Python reader API; a seeded sample also goes through `jaxmbd.cli.main`
in-process and a smaller one through a real `python -m jaxmbd.cli` subprocess. Each outcome is:

* clear: an expected error whose message names the file and a line or field (CLI: exit code
  != 0 and one `jaxmbd: error:` line, no traceback);
* valid: a valid variant (CRLF, UTF-8 BOM, padded header) read equal to the original;
* informational: a corrupted variant accepted with a warning naming the file, a documented
  missing-marker cell (NaN in TRC/C3D/CSU markers), or a corruption of a part the reader does
  not use (the result equals the original's);
* unclear: a traceback, an unexpected exception type, a message without file and line/field,
  or a valid variant refused;
* silent: accepted without a warning with a changed or non-finite result.

Truncations cut a line right after its first separator: a cut inside the last number of a file
reads as a shorter number, which no text format can detect.

Usage: `python benchmarks/fuzz_inputs.py [--count N] [--cli N] [--subprocess N] [--seed S]`;
prints JSON counts and the unclear and silent cases; exit 1 when there are any.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import math
import pathlib
import re
import subprocess
import sys
import tempfile
import warnings

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "datasets"
S01 = "opensim-subject01"
EXPECTED = (ValueError, OSError)  # DataFormatError, ModelError, PlausibilityError are ValueErrors
_SKIP_FIELDS = {"source", "path", "line", "row_lines", "header", "comments", "title", "datafile"}


@dataclasses.dataclass
class Source:
    """One original file: `fmt` picks the mutations, `read` the Python reader (a signature)."""

    name: str
    path: pathlib.Path
    fmt: str
    read: object
    cli: str | None = None
    schema: bool = True  # False: the reader takes any column or marker names (a rename is read as such)


@dataclasses.dataclass
class Case:
    """One variant file of a source and how it came about; `valid` variants must read equal."""

    source: Source
    kind: str
    path: pathlib.Path
    valid: bool = False
    missing_marker: bool = False


# signatures of what a reader returned --------------------------------------------------------
def signature(obj, prefix="") -> dict:
    """{key path: value} of a reader's result (arrays, numbers, strings), file names left out."""
    import jax

    if isinstance(obj, jax.Array):
        obj = np.asarray(obj)
    if isinstance(obj, np.ndarray):
        return {prefix: obj}
    if isinstance(obj, (str, int, float, bool, type(None))):
        return {prefix: obj}
    if dataclasses.is_dataclass(obj):
        items = ((f.name, getattr(obj, f.name)) for f in dataclasses.fields(obj))
    elif isinstance(obj, dict) or hasattr(obj, "items"):
        items = obj.items()
    elif isinstance(obj, (list, tuple)):
        items = enumerate(obj)
    else:
        return {prefix: repr(obj)}
    out = {}
    for key, value in items:
        if key not in _SKIP_FIELDS:
            out.update(signature(value, f"{prefix}.{key}"))
    return out


def same(a: dict, b: dict) -> bool:
    """Equal signatures (arrays equal with NaN equal to NaN)."""
    if a.keys() != b.keys():
        return False
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            x, y = np.asarray(x), np.asarray(y)
            if x.shape != y.shape or x.dtype.kind != y.dtype.kind:
                return False
            if x.dtype.kind == "f" and not np.array_equal(x, y, equal_nan=True):
                return False
            if x.dtype.kind != "f" and not np.array_equal(x, y):
                return False
        elif isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y):
            continue
        elif x != y:
            return False
    return True


def nonfinite(sig: dict) -> int:
    """Count of non-finite float values in a signature."""
    return sum(int(np.sum(~np.isfinite(v))) for v in sig.values() if isinstance(v, np.ndarray) and v.dtype.kind == "f")


# the sources ---------------------------------------------------------------------------------
def sources(shared: pathlib.Path, work: pathlib.Path) -> list[Source]:
    """The shared files and the zoo models, each with its reader."""
    from jaxmbd import datasets as ds
    from jaxmbd.io import load_model, zoo_names, zoo_path

    s01 = shared / S01
    osim = ds.read_osim(s01 / "subject01.osim")
    out = [
        Source("ik", s01 / "subject01_walk_IK.mot", "storage", lambda p: ds.read_coordinates(ds.read_storage(p), osim), "ik"),
        Source("grf", s01 / "subject01_walk_grf.mot", "storage", lambda p: _no_angle_flag(ds.read_grf(p)), "grf"),
        Source("id", s01 / "subject01_walk_ID.sto", "storage", lambda p: _no_angle_flag(ds.read_storage(p)), "reference", False),
        Source("trc", s01 / "subject01_walk.trc", "trc", ds.read_trc, schema=False),
        Source("trc-static", s01 / "subject01_static.trc", "trc", ds.read_trc, schema=False),
        Source("csu", shared / "csu-gait2d-subject7" / "rawdata.txt", "csu", ds.read_csu, "csu"),
        Source("subject01.osim", s01 / "subject01.osim", "xml", ds.read_osim, "model"),
    ]
    out += [Source(p.name, p, "xml", ds.read_osim) for p in sorted((shared / "opensim-models").glob("*.osim"))]
    out += [Source(f"{n}.toml", zoo_path(n), "toml", load_model, "toml") for n in zoo_names()]
    c3d = _write_c3d(s01 / "subject01_walk.trc", work / "subject01_walk.c3d")
    if c3d is not None:
        out.append(Source("c3d", c3d, "c3d", ds.read_c3d, schema=False))
    return out


def _no_angle_flag(record):
    """A storage record without its inDegrees flag when no column is an angle (it changes nothing)."""
    if any(u in ("deg", "rad", "") for u in record.units):
        return record
    return dataclasses.replace(record, in_degrees=None) if hasattr(record, "in_degrees") else record


def _write_c3d(trc_path, dest):
    """A C3D of the TRC's markers (mm, float) written with ezc3d, or None without ezc3d."""
    try:
        import ezc3d
    except ImportError:
        return None
    from jaxmbd.datasets import read_trc

    m = read_trc(trc_path)
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [m.rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = list(m.names)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    pts = np.ones((4, len(m.names), m.n))
    pts[:3] = np.nan_to_num(np.moveaxis(np.asarray(m.positions) * 1e3, (0, 1, 2), (2, 1, 0)))
    c["data"]["points"] = pts
    c.write(str(dest))
    return dest


# mutations -----------------------------------------------------------------------------------
def _lines(data: bytes) -> list[bytes]:
    return data.split(b"\n")


def _join(lines) -> bytes:
    return b"\n".join(lines)


def _table_start(fmt: str, lines: list[bytes]) -> tuple[int, int]:
    """(label line index, first data line index) of a tabular text file."""
    if fmt == "storage":
        end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == b"endheader")
        return end + 1, end + 2
    if fmt == "trc":
        return 3, 5
    head = next(i for i, ln in enumerate(lines) if ln.strip())
    return head, head + 1


def _cells(line: bytes, fmt: str) -> list[bytes]:
    return line.split(b"\t")


def _set_cell(lines, row, col, text: bytes, fmt) -> list[bytes]:
    out = list(lines)
    cells = _cells(out[row], fmt)
    cells[col] = text
    out[row] = b"\t".join(cells)
    return out


def _truncate(rng, data: bytes) -> bytes:
    """Cut one line (chosen by rng) right after its first separator, and end the file there."""
    lines = _lines(data)
    choices = [i for i, ln in enumerate(lines) if re.search(rb"[\t =<,]", ln.strip())]
    i = int(rng.choice(choices))
    m = re.search(rb"[\t =<,]", lines[i].lstrip())
    lead = len(lines[i]) - len(lines[i].lstrip())
    return _join(lines[:i] + [lines[i][: lead + m.end()]])


def _garbage(rng, n: int, nul: bool) -> bytes:
    g = bytes(rng.integers(0, 256, n, dtype=np.uint8))
    return g + b"\x00" if nul else g.replace(b"\x00", b"\x01")


def generic(rng, data: bytes) -> list[tuple[str, bytes, bool]]:
    """Mutations of any file: empty, truncated, garbage, CRLF and BOM (valid)."""
    out = [("empty", b"", False), ("garbage-file", _garbage(rng, 700, True), False)]
    out += [(f"truncated-{k}", _truncate(rng, data), False) for k in range(3)]
    lines = _lines(data)
    for k, nul in enumerate((False, True)):
        i = int(rng.integers(0, len(lines)))
        cut = int(rng.integers(0, len(lines[i]) + 1))
        spliced = lines[i][:cut] + _garbage(rng, 12, nul) + lines[i][cut:]
        out.append((f"garbage-splice-{k}", _join(lines[:i] + [spliced] + lines[i + 1 :]), False))
    crlf = data.replace(b"\r\n", b"\n").replace(b"\n", b"\r\n")
    out += [("crlf", crlf, True), ("bom", b"\xef\xbb\xbf" + data, True)]
    return out


def tabular(rng, fmt: str, data: bytes) -> list[tuple[str, bytes, bool]]:
    """Cell, column and unit mutations of a storage, TRC or CSU table."""
    lines = _lines(data)
    label, first = _table_start(fmt, lines)
    rows = [i for i in range(first, len(lines)) if lines[i].strip()]
    labels = _cells(lines[label], fmt)
    skip = 2 if fmt == "trc" else 1  # Frame# and Time, or time
    out = []
    for text in (b"NaN", b"NaN", b"inf", b"-inf", b"1e308", b"-1e308", b"1e999", b"nan(ind)"):
        row = int(rng.choice(rows))
        ncell = len(_cells(lines[row], fmt))
        col = int(rng.integers(skip, ncell if fmt != "trc" else ncell - 1))
        out.append((f"cell-{text.decode()}", _join(_set_cell(lines, row, col, text, fmt)), False))
    row = int(rng.choice(rows))
    out.append(("cell-time-nan", _join(_set_cell(lines, row, skip - 1, b"NaN", fmt)), False))
    width = len(labels)
    if fmt != "trc":
        for k in range(2):
            col = int(rng.integers(1 if k else 0, width))
            out.append((f"drop-column-{k}", _join(_map_columns(lines, label, lambda c, col=col: c[:col] + c[col + 1 :])), False))
        col = int(rng.integers(1, width))
        out.append(("duplicate-column", _join(_map_columns(lines, label, lambda c: c + [c[col]])), False))
        col = int(rng.integers(1, width))
        renamed = _set_cell(lines, label, col, b"renamed_" + labels[col].strip().lstrip(b"%").strip(), fmt)
        out.append(("rename-column", _join(renamed), False))
    else:
        names = lines[label].split(b"\t")
        col = int(rng.integers(2, len(names)))
        out.append(("rename-marker", _join(_set_cell(lines, label, col, b"renamed" if names[col].strip() else b"x", fmt)), False))
        out.append(("drop-last-cell", _join([ln.rsplit(b"\t", 1)[0] if i in rows[:3] else ln for i, ln in enumerate(lines)]), False))
    out += units(fmt, lines, label, rows)
    out.append(("padded-header", _pad(fmt, lines, label), True))
    return out


def _map_columns(lines, label, f) -> list[bytes]:
    """Apply f (list of cells -> list of cells) to the label line and every row after it."""
    out = list(lines)
    for i in range(label, len(lines)):
        if lines[i].strip():
            out[i] = b"\t".join(f(lines[i].split(b"\t")))
    return out


def units(fmt, lines, label, rows) -> list[tuple[str, bytes, bool]]:
    """Unit mix-ups: the inDegrees flag or the TRC unit flipped, CSU markers written in mm."""
    data = _join(lines)
    if fmt == "storage":
        if re.search(rb"inDegrees=yes", data):
            return [("indegrees-flipped", data.replace(b"inDegrees=yes", b"inDegrees=no"), False)]
        return [("indegrees-flipped", data.replace(b"inDegrees=no", b"inDegrees=yes"), False)]
    if fmt == "trc":
        keys, values = lines[1].split(b"\t"), lines[2].split(b"\t")
        k = [x.strip() for x in keys].index(b"Units")
        other = b"m" if values[k].strip() == b"mm" else b"mm"
        return [("units-flipped", _join(_set_cell(lines, 2, k, other, fmt)), False)]
    cols = [k for k, c in enumerate(lines[label].split(b"\t")) if b".Pos" in c]

    def to_mm(cells):
        return [repr(float(c) * 1000).encode() if k in cols and c.strip().lower() != b"nan" else c for k, c in enumerate(cells)]

    return [("markers-in-mm", _join(lines[: label + 1] + [b"\t".join(to_mm(ln.split(b"\t"))) if ln.strip() else ln for ln in lines[label + 1 :]]), False)]


def _pad(fmt, lines, label) -> bytes:
    """A valid variant: spaces around header separators and values, blank lines in the header."""
    out = list(lines)
    if fmt == "storage":
        for i in range(1, label - 1):
            out[i] = re.sub(rb"^([^=]+)=(.*)$", rb"\1 = \2  ", out[i])
        out.insert(1, b"")
    elif fmt == "trc":
        out[2] = b"\t".join(b" " + c + b" " for c in out[2].split(b"\t"))
    else:
        out[label] = b"%   " + out[label].lstrip()[1:].strip() + b"\t"
    return _join(out)


_XML_NUMBERS = rb"<(mass|mass_center|inertia|inertia_[xyz]{2}|location_in_parent|orientation_in_parent|location|orientation|translation|default_value|range|gravity)>([^<]*)</\1>"


def xml(rng, data: bytes) -> list[tuple[str, bytes, bool]]:
    """Numeric element corruptions of an .osim and a padded (indented) valid variant."""
    found = list(re.finditer(_XML_NUMBERS, data))
    out = []
    for text in (b"NaN", b"inf", b"1e308", b"-5", b"heavy", b""):
        m = found[int(rng.integers(0, len(found)))] if text != b"-5" else next(
            (f for f in found if f.group(1) == b"mass" and float(f.group(2)) > 0), found[0])
        numbers = m.group(2).split()
        numbers[int(rng.integers(0, len(numbers)))] = text
        new = b"<%s>%s</%s>" % (m.group(1), b" ".join(numbers), m.group(1))
        out.append((f"element-{m.group(1).decode()}-{text.decode() or 'empty'}", data[: m.start()] + new + data[m.end() :], False))
    lines = _lines(data)
    out.append(("padded-header", _join(lines[:1] + [b"  " + ln if ln.strip() else ln for ln in lines[1:]]), True))
    return out


_TOML_NUMBERS = rb"(?m)^(\s*(?:mass|inertia|length|k|c|l0|alpha|beta|radius|stiffness|amplitude|omega|value)\s*=\s*)([-+0-9.eE]+)\s*$"


def toml(rng, data: bytes) -> list[tuple[str, bytes, bool]]:
    """Value corruptions of a model TOML: non-finite, huge, negative, text; gravity, keys."""
    found = list(re.finditer(_TOML_NUMBERS, data))
    out = []
    for text in (b"nan", b"inf", b"1e308", b"-1.0", b'"heavy"'):
        pool = [m for m in found if m.group(1).strip().startswith((b"mass", b"inertia"))] if text == b"-1.0" else found
        m = pool[int(rng.integers(0, len(pool)))]
        out.append((f"value-{text.decode()}", data[: m.start(2)] + text + data[m.end(2) :], False))
    if re.search(rb"(?m)^gravity\s*=", data):
        bad = re.sub(rb"(?m)^gravity\s*=.*$", b"gravity = [0.0, -9.81, 0.0]", data)
    else:
        bad = b"gravity = [0.0, -9.81, 0.0]\n" + data
    out.append(("gravity-length", bad, False))
    out.append(("renamed-key", re.sub(rb"(?m)^(\s*)mass(\s*=)", rb"\1masss\2", data, count=1), False))
    m = re.search(rb"(?m)^\s*mass\s*=.*$", data)
    out.append(("duplicate-key", data[: m.end()] + b"\n" + m.group(0) + data[m.end() :], False))
    out.append(("truncated-table", data[: data.rindex(b"[[")] + b"[[bodies]]\nname = ", False))
    out.append(("padded-header", b"# padded\n\n" + re.sub(rb"(?m)^(\w+)\s*=\s*", rb"  \1   =   ", data), True))
    return out


def c3d(rng, data: bytes, source: Source, work) -> list[tuple[str, bytes, bool]]:
    """Truncations and garbage of a C3D, and its point unit flipped (mm data said to be m)."""
    out = [("empty", b"", False), ("header-only", data[:512], False), ("garbage-file", _garbage(rng, 2048, True), False)]
    out += [(f"truncated-{f}", data[: int(len(data) * f)], False) for f in (0.3, 0.6, 0.9, 0.995)]
    cut = int(rng.integers(1024, len(data) - 64))
    out.append(("garbage-splice", data[:cut] + _garbage(rng, 64, True) + data[cut + 64 :], False))
    import ezc3d

    c = ezc3d.c3d(str(source.path))
    c["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
    flipped = pathlib.Path(work) / "flipped.c3d"
    c.write(str(flipped))
    out.append(("units-flipped", flipped.read_bytes(), False))
    return out


def variants(rng, source: Source, work: pathlib.Path) -> list[Case]:
    """Every variant file of one source, written under `work`."""
    data = source.path.read_bytes()
    if source.fmt == "c3d":
        made = c3d(rng, data, source, work)
    else:
        made = generic(rng, data)
        if source.fmt in ("storage", "trc", "csu"):
            made += tabular(rng, source.fmt, data)
        elif source.fmt == "xml":
            made += xml(rng, data)
        else:
            made += toml(rng, data)
    cases = []
    for k, (kind, content, valid) in enumerate(made):
        path = work / f"{source.name.replace('.', '_')}-{k:02d}-{re.sub(r'[^A-Za-z0-9-]', '_', kind)}{source.path.suffix}"
        path.write_bytes(content)
        missing = source.fmt in ("trc", "csu", "c3d") and kind in ("cell-NaN", "cell-nan(ind)") and _is_marker_cell(source, content, data)
        cases.append(Case(source, kind, path, valid, missing))
    return cases


def _is_marker_cell(source, content: bytes, original: bytes) -> bool:
    """A NaN put in a marker column (TRC: any; CSU: a .Pos column): a documented missing marker."""
    if source.fmt == "trc":
        return True
    a, b = _lines(content), _lines(original)
    row = next(i for i, (x, y) in enumerate(zip(a, b)) if x != y)
    col = next(k for k, (x, y) in enumerate(zip(a[row].split(b"\t"), b[row].split(b"\t"))) if x != y)
    head = next(i for i, ln in enumerate(b) if ln.strip())
    return b".Pos" in b[head].split(b"\t")[col]


# classification ------------------------------------------------------------------------------
def names_place(message: str, path: pathlib.Path) -> bool:
    """Does an error message name the file and a line, field, column or model-file key?"""
    if path.name not in message:
        return False
    rest = message.split(path.name, 1)[1]
    return bool(re.search(r"line \d+|field |column|key '|^: [\w\[\]()' .:-]+: ", rest))


def read_python(case: Case, original: dict) -> tuple[str, str]:
    """(outcome, detail) of reading the variant through the Python reader."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = case.source.read(case.path)
        except EXPECTED as e:
            message = str(e)
            if case.valid:
                return "unclear", f"valid variant refused: {type(e).__name__}: {message}"
            if names_place(message, case.path):
                return "clear", message
            return "unclear", f"{type(e).__name__}: {message}"
        except Exception as e:  # noqa: BLE001 - any other exception is what the harness looks for
            return "unclear", f"unexpected {type(e).__name__}: {e}"
    sig = signature(result)
    warned = [str(w.message) for w in caught if case.path.name in str(w.message)]
    if case.valid:
        return ("valid", "") if same(sig, original) else ("silent", "valid variant read differently")
    if nonfinite(sig) > nonfinite(original) and not (case.missing_marker or warned):
        return "silent", f"accepted with {nonfinite(sig) - nonfinite(original)} more non-finite values"
    if same(sig, original):
        return "informational", "the corrupted part is not used by the reader"
    if case.missing_marker:
        return "informational", "documented missing-marker convention"
    if not case.source.schema and case.kind.startswith("rename"):
        return "informational", "a reader without a column schema reads the new name"
    if warned:
        return "informational", f"warning: {warned[0]}"
    return "silent", "accepted with a changed result and no warning"


# command line --------------------------------------------------------------------------------
def argv(case: Case, shared: pathlib.Path, out: pathlib.Path) -> list[str]:
    """The jaxmbd command line that reads the variant (in place of its original)."""
    s01 = shared / S01
    if case.source.cli == "toml":
        return ["kinematics" if _driven(case.source.path) else "simulate", str(case.path), "--t1", "0.02", "--dt", "0.01", "--out", str(out / "out.csv")]
    if case.source.cli == "csu":
        return ["inverse-dynamics", "--trial", "csu", "--data", str(case.path), "--out", str(out)]
    files = {"ik": s01 / "subject01_walk_IK.mot", "grf": s01 / "subject01_walk_grf.mot", "model": s01 / "subject01.osim"}
    files[case.source.cli] = case.path
    line = ["inverse-dynamics", "--ik", str(files["ik"]), "--model", str(files["model"]), "--external-loads",
            str(s01 / "subject01_walk_grf.xml"), "--grf", str(files["grf"]), "--t0", "0.6", "--t1", "0.7", "--out", str(out)]  # fmt: skip
    if case.source.cli == "reference":
        line += ["--reference", str(case.path)]
    return line


def _driven(path) -> bool:
    from jaxmbd.io import load_model

    return load_model(path).ndof == 0


def _output(out: pathlib.Path):
    """The numeric result file of a run, or None."""
    for name in ("inverse_dynamics.csv", "inverse_dynamics_csu.csv", "out.csv"):
        if (out / name).is_file():
            return np.genfromtxt(out / name, delimiter=",", skip_header=1)
    return None


def run_cli(line: list[str], subprocess_run: bool) -> tuple[int, str]:
    """(exit code, stderr) of the command line, in-process or in a subprocess."""
    if subprocess_run:
        p = subprocess.run([sys.executable, "-m", "jaxmbd.cli", *line], capture_output=True, text=True, cwd=ROOT, timeout=600)
        return p.returncode, p.stderr
    from jaxmbd.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = main(line)
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
        except BaseException as e:  # noqa: BLE001 - an escaping exception is a finding
            return 1, f"Traceback (escaped main): {type(e).__name__}: {e}"
    return code, err.getvalue()


def classify_cli(case: Case, code: int, stderr: str, result, baseline) -> tuple[str, str]:
    """(outcome, detail) of one command-line run."""
    errors = [ln for ln in stderr.splitlines() if ln.startswith("jaxmbd: error:")]
    if "Traceback" in stderr or code not in (0, 2):
        return "unclear", f"exit {code}: {stderr.strip()[-300:]}"
    if code == 2:
        if case.valid:
            return "unclear", f"valid variant refused: {errors}"
        if len(errors) == 1 and names_place(errors[0], case.path):
            return "clear", errors[0]
        return "unclear", f"{len(errors)} error line(s): {errors or stderr.strip()[-200:]}"
    if result is None or not np.all(np.isfinite(result)):
        return "silent", "exit 0 with a missing or non-finite result"
    equal = baseline is not None and result.shape == baseline.shape and np.allclose(result, baseline, rtol=1e-9, atol=1e-12)
    if case.valid:
        return ("valid", "") if equal else ("silent", "valid variant gave a different result")
    if equal:
        return "informational", "the corrupted part is not used"
    warned = [ln for ln in stderr.splitlines() if ln.startswith("jaxmbd: warning:") and case.path.name in ln]
    if warned:
        return "informational", warned[0]
    return "silent", "exit 0 with a changed result and no warning naming the file"


def cli_sample(rng, cases, python_outcomes, n: int) -> list[Case]:
    """A seeded sample of the cases with a command line: every accepted corrupted variant of
    a fast route first (up to n/4), then valid ones (n/8), then refused ones."""
    routed = [c for c in cases if c.source.cli]
    accepted = [c for c in routed if not c.valid and python_outcomes[id(c)] in ("informational", "silent")]
    valid = [c for c in routed if c.valid]
    refused = [c for c in routed if not c.valid and c not in accepted]
    pick = []
    for pool, k in ((accepted, n // 4), (valid, n // 8), (refused, n)):
        order = [pool[i] for i in rng.permutation(len(pool))]
        pick += order[: max(0, min(k, n - len(pick)))]
    return pick


def main(argv_=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", default=str(SHARED), help="the shared datasets folder")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--count", type=int, default=0, help="read at most this many variants (0: all)")
    parser.add_argument("--cli", type=int, default=40, help="variants run through jaxmbd.cli.main in-process")
    parser.add_argument("--subprocess", type=int, default=20, help="variants run through a real subprocess")
    parser.add_argument("--json", help="also write the full outcome list here")
    args = parser.parse_args(argv_)
    import jax

    jax.config.update("jax_enable_x64", True)
    shared = pathlib.Path(args.data)
    rng = np.random.default_rng(args.seed)
    with tempfile.TemporaryDirectory(prefix="jaxmbd-fuzz-") as tmp:
        work = pathlib.Path(tmp)
        srcs = sources(shared, work)
        cases = [c for s in srcs for c in variants(rng, s, work)]
        if args.count:
            cases = [cases[i] for i in sorted(rng.permutation(len(cases))[: args.count])]
        originals = {}
        for s in srcs:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                originals[s.name] = signature(s.read(s.path))
        outcomes = []
        python = {}
        for c in cases:
            outcome, detail = read_python(c, originals[c.source.name])
            python[id(c)] = outcome
            outcomes.append(dict(route="python", source=c.source.name, kind=c.kind, outcome=outcome, detail=detail[:300]))
        sample = cli_sample(rng, cases, python, args.cli)
        sub = set(id(c) for c in [sample[i] for i in rng.permutation(len(sample))[: args.subprocess]])
        baselines = {}
        for c in sample:
            for route in ("cli", "subprocess") if id(c) in sub else ("cli",):
                outcomes.append(_cli_case(c, route, shared, work, baselines))
    counts = {k: sum(o["outcome"] == k for o in outcomes) for k in ("clear", "valid", "informational", "unclear", "silent")}
    counts["total"] = len(outcomes)
    counts["variants"] = len(cases)
    bad = [o for o in outcomes if o["outcome"] in ("unclear", "silent")]
    print(json.dumps({"counts": counts, "unclear_and_silent": bad}, indent=1))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(outcomes, indent=1))
    return 1 if bad else 0


def _cli_case(case: Case, route: str, shared, work, baselines) -> dict:
    """Run one sampled case through the command line; the original's run is the baseline."""
    out = work / f"out-{case.path.stem}-{route}"
    line = argv(case, shared, out)
    code, stderr = run_cli(line, route == "subprocess")
    result = _output(out) if code == 0 else None
    baseline = None
    if code == 0:
        key = case.source.name
        if key not in baselines:
            base = Case(case.source, "original", case.source.path)
            bout = work / f"baseline-{key}"
            run_cli(argv(base, shared, bout), False)
            baselines[key] = _output(bout)
        baseline = baselines[key]
    outcome, detail = classify_cli(case, code, stderr, result, baseline)
    return dict(route=route, source=case.source.name, kind=case.kind, outcome=outcome, detail=detail[:300])


if __name__ == "__main__":
    sys.exit(main())
