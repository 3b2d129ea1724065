"""Files written whole or not at all (jaxmbd.files): a table or a figure whose writer fails midway
leaves the previous file byte for byte and no temporary beside it; a finished write replaces it,
keeps its permission bits, and writes the CSV formats the project's readers expect."""

import csv
import os

import numpy as np
import pytest

from jaxmbd import files


class Killed(Exception):
    """Stands for a crash inside a writer."""


def _names(folder):
    return sorted(p.name for p in folder.iterdir())


def test_a_table_write_interrupted_midway_keeps_the_old_table(tmp_path):
    path = tmp_path / "sweep.csv"
    files.write_csv(path, ["index", "x"], [[0, "1.5"], [1, "2.5"]])
    before = path.read_bytes()

    def rows():
        yield [0, "9.0"]
        yield [1, "9.0"]
        raise Killed  # after two rows reached the temporary file

    with pytest.raises(Killed):
        files.write_csv(path, ["index", "x"], rows())
    assert path.read_bytes() == before
    assert _names(tmp_path) == ["sweep.csv"]


class _HalfWriter:
    """A figure whose `savefig` writes the start of a PNG, then fails."""

    def savefig(self, handle, **options):
        handle.write(b"\x89PNG\r\n\x1a\n" + b"\0" * 100)
        raise Killed


def test_a_figure_write_interrupted_midway_keeps_the_old_png(tmp_path):
    path = tmp_path / "map_metric.png"
    fig, ax = files.figure((2, 2))
    ax.plot([0, 1], [1, 0])
    files.save_figure(fig, path, dpi=30)
    before = path.read_bytes()
    assert before.startswith(b"\x89PNG\r\n\x1a\n") and len(before) > 200
    with pytest.raises(Killed):
        files.save_figure(_HalfWriter(), path)
    assert path.read_bytes() == before
    assert _names(tmp_path) == ["map_metric.png"]


def test_a_failed_rename_keeps_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "report.json"
    files.write_atomic(path, "old\n")
    monkeypatch.setattr(files.os, "replace", lambda *a: (_ for _ in ()).throw(Killed()))
    with pytest.raises(Killed):
        files.write_atomic(path, "new\n")
    assert path.read_text() == "old\n"
    assert _names(tmp_path) == ["report.json"]


def test_a_replaced_file_keeps_its_mode_and_a_new_one_follows_the_umask(tmp_path):
    old = tmp_path / "kept.csv"
    old.write_text("a\n")
    os.chmod(old, 0o640)
    files.write_atomic(old, "b\n")
    assert old.read_text() == "b\n" and (old.stat().st_mode & 0o777) == 0o640
    umask = os.umask(0o022)
    os.umask(umask)
    new = tmp_path / "new.csv"
    files.write_atomic(new, b"x")
    assert (new.stat().st_mode & 0o777) == 0o666 & ~umask


def test_csv_formats_match_the_csv_module(tmp_path):
    """The default lines are `csv.writer`'s ("\\r\\n", quoting where needed); the engine's
    tables use "\\n" and `repr` numbers, which round-trip float64 exactly."""
    header, rows = ["t", "a,b", 'say "x"'], [["0.1", "1", "z"], [repr(1 / 3), "nan", "-inf"]]
    path = tmp_path / "t.csv"
    files.write_csv(path, header, rows)
    with open(path, newline="") as f:
        assert list(csv.reader(f)) == [header, *rows]
    assert path.read_bytes() == b't,"a,b","say ""x"""\r\n0.1,1,z\r\n0.3333333333333333,nan,-inf\r\n'
    assert files.csv_line(header) == 't,"a,b","say ""x"""\r\n'
    values = np.array([[0.1, 1 / 3], [2e-17, -1.5]])
    files.write_csv(path, ["t", "q"], (map(repr, r) for r in values.tolist()), lineterminator="\n")
    assert path.read_text() == "t,q\n0.1,0.3333333333333333\n2e-17,-1.5\n"
    np.testing.assert_array_equal(np.loadtxt(path, delimiter=",", skiprows=1), values)


def test_open_atomic_takes_text_or_bytes_only(tmp_path):
    with pytest.raises(ValueError, match="mode must be 'w' or 'wb', got 'a'"):
        with files.open_atomic(tmp_path / "x", "a"):
            pass
    assert _names(tmp_path) == []
