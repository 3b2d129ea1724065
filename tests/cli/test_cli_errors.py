"""The command line's error contract: an expected error is one line and exit status 2 (an empty
model file, a missing ground-reaction column, a negative Baumgarte alpha), a bug prints its
traceback and asks for a report (exit 1), an interrupt exits 130."""

from jaxmbd.cli import main

from helpers import write_file
from helpers.paths import SUBJECT01 as S01
from helpers.paths import needs_shared

PENDULUM = "double-pendulum"

def _run(capsys, argv):
    code = main(argv)
    return code, capsys.readouterr().err


def test_cli_expected_error_is_one_line_exit_2(tmp_path, capsys):
    code, err = _run(capsys, ["simulate", str(write_file(tmp_path, "m.toml", "")), "--t1", "0.1", "--dt", "0.01", "--out", str(tmp_path / "o.csv")])
    assert code == 2 and err.count("\n") == 1 and err.startswith("jaxmbd: error: ") and "m.toml: line 1" in err


def test_cli_bug_prints_traceback_and_report_note(tmp_path, capsys, monkeypatch):
    import jaxmbd.cli as cli

    monkeypatch.setattr(cli, "_load", lambda spec: (_ for _ in ()).throw(ZeroDivisionError("boom")))
    code, err = _run(capsys, ["simulate", "pendulum", "--t1", "0.1", "--dt", "0.01", "--out", str(tmp_path / "o.csv")])
    assert code == 1 and "Traceback" in err and "ZeroDivisionError" in err and "internal error, please report it" in err


def test_cli_keyboard_interrupt_exits_130(tmp_path, capsys, monkeypatch):
    import jaxmbd.cli as cli

    def interrupt(spec):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_load", interrupt)
    code, err = _run(capsys, ["simulate", "pendulum", "--t1", "0.1", "--dt", "0.01", "--out", str(tmp_path / "o.csv")])
    assert code == 130 and err.strip() == "jaxmbd: interrupted"


@needs_shared
def test_cli_missing_grf_column_is_one_line(tmp_path, capsys):
    lines = (S01 / "subject01_walk_grf.mot").read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if ln.strip() == "endheader")
    k = lines[end + 1].split("\t").index("ground_force_vy")
    cut = lines[: end + 1] + ["\t".join(c for j, c in enumerate(ln.split("\t")) if j != k) for ln in lines[end + 1 :]]
    grf = write_file(tmp_path, "g.mot", "\n".join(cut) + "\n")
    argv = ["inverse-dynamics", "--ik", str(S01 / "subject01_walk_IK.mot"), "--model", str(S01 / "subject01.osim"),
            "--grf", str(grf), "--out", str(tmp_path / "o")]  # fmt: skip
    code, err = _run(capsys, argv)
    errors = [ln for ln in err.splitlines() if ln.startswith("jaxmbd: error:")]
    assert code == 2 and len(errors) == 1 and "g.mot" in errors[0] and "ground_force_vy" in errors[0]


def test_cli_refuses_negative_alpha_in_one_line(tmp_path, capsys):
    code = main(["simulate", PENDULUM, "--t1", "0.1", "--dt", "0.001", "--alpha", "-5", "--out", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "alpha must be >= 0" in err[0]
    assert not (tmp_path / "o.csv").exists()
