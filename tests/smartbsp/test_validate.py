"""The validation layer and the command line's handler: every bad value exits with status 2 in one
line naming the option, before any work or any file is written; any other failure is one line and
exit status 1 (the traceback only with --debug)."""
import argparse
import math
import os
import subprocess
import sys

import pytest
from cli_testing import errors_of

from smartbsp import validate as v
from smartbsp.cli import main
from smartbsp.errors import InputError


def assert_one_line_error(caplog, capsys, *fragments):
    errors = errors_of(caplog)
    assert len(errors) == 1, errors
    assert "\n" not in errors[0]
    for fragment in fragments:
        assert fragment in errors[0], errors[0]
    out = capsys.readouterr()
    assert "Traceback" not in out.out + out.err + caplog.text
    return errors[0]


def tree(folder):
    return sorted(os.path.relpath(os.path.join(d, n), folder) for d, dirs, files in os.walk(folder)
                  for n in dirs + files)


# ---------------------------------------------------------------------------------------------
# value checks


@pytest.mark.parametrize("value,kw,ok", [
    (1.5, {}, True), (math.nan, {}, False), (math.inf, {}, False), (-math.inf, {}, False), (10**400, {}, False),
    ("1", {}, False), (True, {}, False), (None, {}, False),
    (0.0, {"lo": 0.0}, True), (0.0, {"lo": 0.0, "lo_open": True}, False), (1.0, {"hi": 1.0}, True),
    (1.0, {"hi": 1.0, "hi_open": True}, False), (-1e-9, {"lo": 0.0}, False),
])
def test_check_number(value, kw, ok):
    if ok:
        assert v.check_number(value, "x", **kw) == value
    else:
        with pytest.raises(InputError, match=r"^x: "):
            v.check_number(value, "x", **kw)


@pytest.mark.parametrize("text", ["nan", "inf", "-inf", "1e999", "abc", "", "0x10"])
def test_real_refuses_non_finite_text(text):
    with pytest.raises(argparse.ArgumentTypeError):
        v.FINITE(text)


def test_integer_and_seed():
    assert v.SEED("0") == 0 and v.SEED(str(v.MAX_SEED)) == v.MAX_SEED
    for bad in ("-1", str(v.MAX_SEED + 1), "1.0", "1e3", "seven"):
        with pytest.raises(argparse.ArgumentTypeError):
            v.SEED(bad)
    with pytest.raises(InputError, match="expected an integer"):
        v.check_int(True, "n")


@pytest.mark.parametrize("name,expected", [
    ("/tmp/x", "tmp_x"), ("../../x", "x"), ("..", "world"), ("", "world"), ("a b/c\\d", "a_b_c_d"),
    (".hidden", "hidden"), ("scenario1_seed0", "scenario1_seed0"), ("x" * 500, "x" * v.MAX_NAME), ("é", "world"),
])
def test_safe_name(name, expected):
    assert v.safe_name(name) == expected
    assert os.path.basename(expected) == expected and not expected.startswith(".")


def test_output_paths(tmp_path):
    (tmp_path / "file").write_text("x")
    (tmp_path / "dir").mkdir()
    assert v.check_out_dir(str(tmp_path / "new" / "deeper"), "--out") == str(tmp_path / "new" / "deeper")
    assert not (tmp_path / "new").exists()  # checking creates nothing
    assert v.check_out_file(str(tmp_path / "dir" / "r.json"), "--json")
    assert v.check_out_file(str(tmp_path / "file"), "--json")  # overwritten atomically
    for check, path, problem in [
        (v.check_out_dir, tmp_path / "file", "is not a folder"),
        (v.check_out_dir, tmp_path / "file" / "sub", "is a file, not a folder"),
        (v.check_out_dir, "/proc/smartbsp-out", "cannot write"),
        (v.check_out_file, tmp_path / "dir", "is a folder"),
        (v.check_out_file, tmp_path / "file" / "r.json", "is a file, not a folder"),
        (v.check_out_file, "/proc/smartbsp.json", "cannot write"),
    ]:
        with pytest.raises(InputError, match=problem):
            check(str(path), "--opt")
    assert sorted(os.listdir(tmp_path)) == ["dir", "file"]  # the write probe left nothing


# ---------------------------------------------------------------------------------------------
# every command, through the real command line


@pytest.fixture
def place(tmp_path, monkeypatch):
    """A working folder holding a file `f` and a folder `d`; runs/ defaults land here."""
    (tmp_path / "f").write_text("keep")
    (tmp_path / "d").mkdir()
    monkeypatch.chdir(tmp_path)
    return tmp_path


MODELS, CHECKPOINTS = "deploy/models", "training/pretrained"
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

BAD = [
    (["train", "--out", "ck", "--entropy-coef", "nan"], "--entropy-coef"),
    (["train", "--out", "ck", "--lr", "inf"], "--lr"),
    (["train", "--out", "ck", "--seed", "-1"], "--seed"),
    (["train", "--out", "ck", "--layers", "0"], "--layers"),
    (["train", "--out", "ck", "--clip", "1"], "--clip"),
    (["train", "--out", "ck", "--fov-deg", "nan"], "--fov-deg"),
    (["train", "--out", "ck", "--threads", "0"], "--threads"),
    (["train", "--out", "f"], "--out"),
    (["train", "--out", "f/ck"], "--out"),
    (["export", CHECKPOINTS, "--out", "f"], "--out"),
    (["verify", MODELS, "--checkpoints", CHECKPOINTS, "--tol", "nan"], "--tol"),
    (["verify", MODELS, "--checkpoints", CHECKPOINTS, "--tie-tol", "-1"], "--tie-tol"),
    (["verify", MODELS, "--checkpoints", CHECKPOINTS, "--samples", "-1"], "--samples"),
    (["verify", MODELS, "--checkpoints", CHECKPOINTS, "--json", "d"], "--json"),
    (["evaluate", "--planner", "exact", "--inflation", "nan"], "--inflation"),
    (["evaluate", "--planner", "exact", "--inflation", "-1"], "--inflation"),
    (["evaluate", "--planner", "exact", "--samples", "1e11"], "--samples"),
    (["evaluate", "--planner", "exact", "--samples", "100000000000"], "--samples"),
    (["evaluate", "--planner", "exact", "--seed", "-1"], "--seed"),
    (["evaluate", "--planner", "exact", "--range-m", "inf"], "--range-m"),
    (["evaluate", "--planner", "exact", "--dataset", "density:nan", "--samples", "5"], "density"),
    (["evaluate", "--planner", "exact", "--json", "d"], "--json"),
    (["evaluate", "--planner", "exact", "--json", "f/x.json"], "--json"),
    (["evaluate", "--planner", "exact", "--json", "/proc/smartbsp/x.json"], "--json"),
    (["bench", "--cpu", "-1"], "--cpu"),
    (["bench", "--cycles", "0"], "--cycles"),
    (["bench", "--fov-deg", "0"], "--fov-deg"),
    (["bench", "--json", "d"], "--json"),
    (["twin", "run", "scenario1:-1"], "scenario1:-1: seed"),
    (["twin", "run", "scenario1:0", "--max-time", "nan"], "--max-time"),
    (["twin", "run", "scenario1:0", "--stuck-time", "nan"], "--stuck-time"),
    (["twin", "run", "scenario1:0", "--seed", "-1"], "--seed"),
    (["twin", "run", "scenario1:0", "--out", "f"], "--out"),
    (["twin", "run", "nosuchfile.json"], "nosuchfile.json"),
    (["twin", "sweep", "--generator", "scenario1", "--seed", "-1"], "--seed"),
    (["twin", "sweep", "--generator", "scenario1", "--worlds", "0"], "--worlds"),
    (["twin", "sweep", "--generator", "scenario1", "--jobs", "0"], "--jobs"),
    (["twin", "sweep", "--generator", "scenario1", "--out", "f"], "--out"),
    (["twin", "sweep", "--generator", "scenario1", "--seed", str(v.MAX_SEED)], "--seed + --worlds"),
    (["hil", "scenario1:0", "--speed", "nan"], "--speed"),
    (["hil", "scenario1:0", "--speed", "9"], "--speed"),
    (["hil", "scenario1:0", "--max-time", "-5"], "--max-time"),
    (["hil", "scenario1:0", "--stuck-time", "inf"], "--stuck-time"),
    (["hil", "scenario1:0", "--seed", "-1"], "--seed"),
    (["hil", "scenario1:0", "--out", "f"], "--out"),
    (["hil", "scenario1:-3"], "scenario1:-3: seed"),
    (["emulate", "board", "--seed", "-1"], "--seed"),
    (["emulate", "rplidar", "--status-every", "nan"], "--status-every"),
    (["emulate", "board", "--start", "nan", "0", "0"], "--start"),
    (["nosuchcommand"], "nosuchcommand"),
    (["twin"], "twin"),
]


@pytest.mark.parametrize("argv,fragment", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_a_bad_argument_exits_2_in_one_line_and_writes_nothing(place, caplog, capsys, argv, fragment):
    argv = [a if a not in (MODELS, CHECKPOINTS) else os.path.join(ROOT, a) for a in argv]
    before = tree(place)
    assert main(argv) == 2
    assert_one_line_error(caplog, capsys, fragment)
    assert tree(place) == before


def test_an_unexpected_failure_is_one_line_exit_1(monkeypatch, caplog, capsys):
    import smartbsp.evaluation

    def boom(*args, **kwargs):
        raise RuntimeError("the evaluation broke\non two lines")

    monkeypatch.setattr(smartbsp.evaluation, "evaluate", boom)
    argv = ["evaluate", "--planner", "exact", "--samples", "5"]
    assert main(argv) == 1
    assert_one_line_error(caplog, capsys, "smartbsp evaluate failed: RuntimeError: the evaluation broke on two lines",
                          "--debug")
    caplog.clear()
    assert main(argv + ["--debug"]) == 1
    assert "Traceback" in caplog.text and "the evaluation broke" in caplog.text


def test_ctrl_c_exits_130(monkeypatch, caplog):
    import smartbsp.evaluation

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(smartbsp.evaluation, "evaluate", interrupted)
    assert main(["evaluate", "--planner", "exact", "--samples", "5"]) == 130
    assert errors_of(caplog) == ["interrupted"]


@pytest.mark.parametrize("argv,status,fragment", [
    (["evaluate", "--planner", "exact", "--inflation", "nan"], 2, "argument --inflation"),
    (["evaluate", "--planner", "exact", "--samples", "5", "--json", "/proc/x/y.json"], 2, "--json"),
    (["twin", "run", "scenario1:0", "--goal-tolerance", "-1", "--start", "0", "0", "0"], 2, "--goal-tolerance"),
])
def test_end_to_end_in_a_process(argv, status, fragment):
    res = subprocess.run([sys.executable, "-m", "smartbsp.cli", *argv], capture_output=True, text=True, timeout=120)
    assert res.returncode == status
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("ERROR") and fragment in lines[0], res.stderr
    assert "Traceback" not in res.stdout + res.stderr


@pytest.mark.parametrize("content,fragment", [
    (b"garbage", "not a readable MCAP run log"), (bytes(range(256)) * 8, "not a readable MCAP run log"),
    (b"\x89MCAP0\r\n\x01\x02", "not a readable MCAP run log"), (None, "cannot read the run log"),
])
def test_replay_of_a_file_that_is_not_a_run_log(place, caplog, capsys, content, fragment):
    if content is None:
        (place / "run.mcap").mkdir()
    else:
        (place / "run.mcap").write_bytes(content)
    before = tree(place)
    assert main(["replay", "run.mcap"]) == 2
    assert_one_line_error(caplog, capsys, "run.mcap: " + fragment)
    assert tree(place) == before
    caplog.clear()
    assert main(["replay", "run.mcap", "--out", "f"]) == 2
    assert_one_line_error(caplog, capsys, "argument --out")
