"""Bad input: every malformed file gives DataFormatError naming the file, the line and the
field; a hypothesis property checks that mutated or random files never raise anything else."""

import re
import string

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_datasets_samples import CSU, GRF, READERS, SAMPLES, STO, TRC, XML, write

from jaxmbd import datasets as ds


def _sub(text, old, new, count=1):
    assert old in text, old
    return text.replace(old, new, count)


def _lines(text, keep):
    return "\n".join(text.split("\n")[:keep]) + "\n"


CASES = [
    # (id, kind, broken text, line, field)
    ("sto-truncated-mid-row", "storage", STO[: STO.index("-30.0") + 5], 12, "hip_flexion_r"),
    ("sto-nrows-not-int", "storage", _sub(STO, "nRows=3", "nRows=three"), 3, "nRows"),
    ("sto-non-numeric", "storage", _sub(STO, "-20.0", "abc"), 11, "knee_angle_r"),
    ("sto-inf", "storage", _sub(STO, "-20.0", "inf"), 11, "knee_angle_r"),
    ("sto-underscore", "storage", _sub(STO, "-20.0", "-2_0"), 11, "knee_angle_r"),
    ("sto-duplicate-column", "storage", _sub(STO, "hip_flexion_r", "knee_angle_r"), 9, "knee_angle_r"),
    ("sto-empty-column-name", "storage", _sub(STO, "\thip_flexion_r", "\t"), 9, "column 4"),
    ("sto-no-time-column", "storage", _sub(STO, "time\t", "t\t"), 9, "t"),
    ("sto-time-not-increasing", "storage", _sub(STO, "      0.02", "      0.005"), 12, "time"),
    ("sto-time-nan", "storage", _sub(STO, "      0.01", "      nan"), 11, "time"),
    ("sto-nan-row", "storage", _sub(STO, "0.51\t-20.0\t21.0\t-6.0", "nan\tnan\tnan\tNaN"), 11, "(all columns)"),
    ("sto-bad-indegrees", "storage", _sub(STO, "inDegrees=yes", "inDegrees=maybe"), 5, "inDegrees"),
    ("sto-no-endheader", "storage", _sub(STO, "endheader", "end"), 12, "endheader"),
    ("sto-no-data", "storage", _lines(STO, 9).replace("nRows=3", "nRows=0"), 9, None),
    ("trc-unknown-units", "trc", _sub(TRC, "\tmm\t", "\tinch\t"), 3, "Units"),
    ("trc-numframes-lies", "trc", _sub(TRC, "\t3\t2\tmm", "\t4\t2\tmm"), 3, "NumFrames"),
    ("trc-nummarkers-lies", "trc", _sub(TRC, "\t3\t2\tmm", "\t3\t3\tmm"), 3, "NumMarkers"),
    ("trc-truncated-mid-row", "trc", TRC[: TRC.index("\t220") + 4], 9, "Heel_z"),
    ("trc-truncated-header", "trc", _lines(TRC, 3), 3, None),
    ("trc-non-numeric", "trc", _sub(TRC, "\t210\t", "\tx1\t"), 8, "Heel_y"),
    ("trc-duplicate-marker", "trc", _sub(TRC, "Heel", "Toe"), 4, "Toe"),
    ("trc-time-not-increasing", "trc", _sub(TRC, "3\t0.02", "3\t0.00"), 9, "Time"),
    ("trc-nan-row", "trc", _sub(TRC, "2\t0.01\t110\t210\t310", "2\t0.01\t\t\t"), 8, "(all columns)"),
    ("trc-not-trc", "trc", _sub(TRC, "PathFileType", "Path"), 1, "PathFileType"),
    ("trc-missing-units-key", "trc", _sub(TRC, "\tUnits\t", "\tUnitz\t"), 2, "Units"),
    ("trc-bad-rate", "trc", _sub(TRC, "100.00\t100.00", "fast\t100.00"), 3, "DataRate"),
    ("grf-missing-column", "grf", _sub(GRF, "\tground_force_vz", "\tground_force_wz"), 7, "ground_force_vz"),
    ("grf-no-groups", "grf", re.sub(r"ground_", "gnd_", GRF), 7, "ground_force_vx"),
    ("grf-non-numeric", "grf", _sub(GRF, "\t701\t", "\t7o1\t"), 9, "ground_force_vy"),
    ("csu-missing-column", "csu", _sub(CSU, "FP2.ForY", "FP2.Fy"), 1, "FP2.ForY"),
    ("csu-missing-posy", "csu", _sub(CSU, "RMT5.PosY", "RMT5.PosZ"), 1, "RMT5.PosY"),
    ("csu-no-header", "csu", CSU[2:], 1, "TimeStamp"),
    ("csu-duplicate-column", "csu", _sub(CSU, "RMT5.PosX", "RHEE.PosX"), 1, "RHEE.PosX"),
    ("csu-non-numeric", "csu", _sub(CSU, "400.0", "4OO.0"), 3, "FP2.ForY"),
    ("csu-truncated", "csu", CSU[: CSU.index("\t500.0")], 4, "FP2.ForY"),
    ("csu-time-not-increasing", "csu", _sub(CSU, "7.02", "7.005"), 4, "TimeStamp"),
    ("csu-nan-row", "csu", _sub(CSU, "0.62\t0.07\t0.82\t0.04\t20.0\t500.0\t375.0", "\t".join(["NaN"] * 7)), 4, "(all columns)"),
    ("xml-malformed", "xml", _sub(XML, "</objects>", "</object>"), 20, None),
    ("xml-no-body", "xml", _sub(XML, "<applied_to_body>calcn_l</applied_to_body>", ""), 14, "applied_to_body"),
    ("xml-same-body", "xml", _sub(XML, "calcn_l", "calcn_r"), 14, "applied_to_body"),
    ("xml-unknown-encoding", "xml", _sub(XML, "UTF-8", "TF-8"), None, None),
    ("xml-no-loads", "xml", _sub(_sub(XML, "<ExternalLoads", "<Loads"), "</ExternalLoads>", "</Loads>"), 2, "ExternalLoads"),
]


@pytest.mark.parametrize("kind,text,line,field", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_file_names_file_line_and_field(tmp_path, kind, text, line, field):
    path = write(tmp_path, text, SAMPLES[kind][1])
    with pytest.raises(ds.DataFormatError) as info:
        READERS[kind](path)
    err = info.value
    assert isinstance(err, ValueError)
    assert str(path) in str(err)
    assert err.line == line, str(err)
    if line is not None:
        assert f"line {line}" in str(err)
    assert err.field == field, str(err)
    if field is not None:
        assert repr(field) in str(err)


# Header counts that disagree with the body: OpenSim reads the data and so does jaxmbd, with a
# DataWarning that names the file, the line and the key.
WARNING_CASES = [
    # (id, kind, text, line, key, rows read)
    ("sto-truncated-rows", "storage", _lines(STO, 11), 3, "nRows", 2),
    ("sto-nrows-lies", "storage", _sub(STO, "nRows=3", "nRows=5"), 3, "nRows", 3),
    ("sto-ncolumns-lies", "storage", _sub(STO, "nColumns=5", "nColumns=4"), 4, "nColumns", 3),
    ("grf-nrows-lies", "grf", _sub(GRF, "nRows=4", "nRows=1501"), 3, "nRows", 4),
]


@pytest.mark.parametrize("kind,text,line,key,rows", [c[1:] for c in WARNING_CASES], ids=[c[0] for c in WARNING_CASES])
def test_header_count_mismatch_is_a_warning_and_the_data_decide(tmp_path, kind, text, line, key, rows):
    path = write(tmp_path, text, SAMPLES[kind][1])
    with pytest.warns(ds.DataWarning) as record:
        out = READERS[kind](path)
    assert out.n == rows
    warning = next(w.message for w in record if isinstance(w.message, ds.DataWarning))
    assert (warning.path, warning.line, warning.field) == (str(path), line, key)


def test_repeated_time_rows_are_dropped_with_a_warning(tmp_path):
    lines = STO.split("\n")
    row = next(k for k, ln in enumerate(lines) if ln.strip().startswith("0.01"))
    path = write(tmp_path, "\n".join(lines[: row + 1] + [lines[row]] + lines[row + 1 :]), ".sto")
    with pytest.warns(ds.DataWarning) as caught:
        st = ds.read_storage(path)
    assert st.n == 3 and list(st.time) == sorted(set(st.time))
    messages = [str(w.message) for w in caught]
    assert any("repeats" in m for m in messages)
    assert any("header says 3 rows but the file has 4 data rows" in m for m in messages), messages  # counted before the drop


def test_grf_external_loads_naming_absent_columns(tmp_path):
    grf = write(tmp_path, GRF, ".mot")
    xml = write(tmp_path, XML.replace("1_ground_force_v<", "2_ground_force_v<"), ".xml")
    with pytest.raises(ds.DataFormatError, match=r"line 7, field '2_ground_force_vx'"):
        ds.read_grf(grf, xml)


def test_binary_file_is_a_format_error(tmp_path):
    with pytest.raises(ds.DataFormatError, match="binary"):
        ds.read_storage(write(tmp_path, b"time\x00\x01", ".sto"))


def test_error_pickles_with_its_fields():
    import pickle

    e = pickle.loads(pickle.dumps(ds.DataFormatError("f.mot", 3, "nRows", "bad")))
    assert (e.path, e.line, e.field, str(e)) == ("f.mot", 3, "nRows", "f.mot, line 3, field 'nRows': bad")


# --- property: a mutated or random file gives a clean record or DataFormatError, nothing else


@st.composite
def mutated(draw, base):
    text = base
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["truncate", "delete", "insert", "replace-cell", "drop-line", "dup-line", "swap-lines"]))
        lines = text.split("\n")
        if op == "truncate":
            text = text[: draw(st.integers(0, len(text)))]
        elif op == "delete" and text:
            i = draw(st.integers(0, len(text) - 1))
            text = text[:i] + text[i + draw(st.integers(1, 8)) :]
        elif op == "insert":
            i = draw(st.integers(0, len(text)))
            junk = draw(st.one_of(st.text(max_size=6), st.sampled_from(["\t", "\n", "nan", "-", "1e999", "=", "%", "<", "endheader\n", "\t\t\t"])))
            text = text[:i] + junk + text[i:]
        elif op == "replace-cell":
            cells = re.split(r"(\t|\n)", text)
            k = draw(st.integers(0, len(cells) - 1))
            cells[k] = draw(st.sampled_from(["", "x", "nan", "NaN", "0", "-1", "1e5", "inf", " ", "1.2.3", "time", "knee_angle_r"]))
            text = "".join(cells)
        elif op in ("drop-line", "dup-line", "swap-lines") and len(lines) > 1:
            i = draw(st.integers(0, len(lines) - 2))
            if op == "drop-line":
                del lines[i]
            elif op == "dup-line":
                lines.insert(i, lines[i])
            else:
                lines[i], lines[i + 1] = lines[i + 1], lines[i]
            text = "\n".join(lines)
    return text


def _clean_or_format_error(reader, path):
    try:
        record = reader(path)
    except ds.DataFormatError:
        return
    assert record is not None


_SETTINGS = settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.mark.filterwarnings("ignore::jaxmbd.datasets.DataWarning")  # mutated header counts read with a warning
@pytest.mark.parametrize("kind", sorted(SAMPLES))
@_SETTINGS
@given(data=st.data())
def test_property_mutated_files(tmp_path, kind, data):
    text, suffix = SAMPLES[kind]
    broken = data.draw(mutated(text))
    _clean_or_format_error(READERS[kind], write(tmp_path, broken, suffix))


@pytest.mark.parametrize("kind", sorted(SAMPLES))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(blob=st.one_of(st.text(alphabet=string.printable + "é%=<>", max_size=300), st.binary(max_size=200)))
def test_property_random_content(tmp_path, kind, blob):
    _clean_or_format_error(READERS[kind], write(tmp_path, blob, SAMPLES[kind][1]))
