"""Model TOML files that cannot be read: empty, binary or truncated files name the line, and
non-physical values the field; a byte-order mark is read."""

import pytest

from jaxmbd import ModelError
from jaxmbd.io import load_model, zoo_path

from helpers import write_file

def _toml(tmp_path, old, new):
    text = zoo_path("pendulum").read_text()
    assert old in text
    return write_file(tmp_path, "m.toml", text.replace(old, new, 1))


def test_toml_reads_with_a_bom(tmp_path):
    p = tmp_path / "m.toml"
    p.write_bytes(b"\xef\xbb\xbf" + zoo_path("pendulum").read_bytes())
    assert load_model(p).nbody == load_model(zoo_path("pendulum")).nbody


@pytest.mark.parametrize("content, match", [(b"", "line 1: empty"), (b"\xff\xfe\x00binary", "line 1: binary"),
                                            (b"[[bodies]]\nname = ", "line 2")])  # fmt: skip
def test_toml_empty_binary_truncated_name_the_line(tmp_path, content, match):
    p = tmp_path / "m.toml"
    p.write_bytes(content)
    with pytest.raises(ModelError, match=match):
        load_model(p)


def test_toml_huge_mass_and_gravity_length(tmp_path):
    text = zoo_path("pendulum").read_text()
    mass = next(ln for ln in text.splitlines() if ln.strip().startswith("mass"))
    with pytest.raises(ModelError, match=r"mass: .*beyond"):
        load_model(_toml(tmp_path, mass, "mass = 1e308"))
    with pytest.raises(ModelError, match=r"m\.toml: gravity: expected a list of 2 numbers"):
        load_model(_toml(tmp_path, "gravity = [0.0, -9.81]", "gravity = [0.0, -9.81, 0.0]"))
