"""One validation layer for what a user hands the product: numbers, seeds, names and output paths.

Every check comes in two forms, so that a command checks all of its arguments before it starts
(before any port opens on the car, before any long run):

- value checks, for values already parsed (a file's field, a config): ``check_number(value, what,
  lo=..., hi=...)``, ``check_int``, ``check_seed``, ``check_out_dir(path, what)``,
  ``check_out_file(path, what)``. Each returns the value or raises ``InputError("<what>: <problem>")``
  (CLI exit status 2);
- argparse types, for command-line strings: ``real(lo, hi)``, ``integer(lo, hi)`` and the ready-made
  ``FINITE``, ``POSITIVE``, ``NON_NEGATIVE``, ``FRACTION``, ``SEED``, ``COUNT``, ``FOV_DEG``,
  ``COORDINATE``, ``OUT_DIR``, ``OUT_FILE``; ``argtype(check)`` turns any value check (for example a
  spec parser that raises InputError) into one. argparse reports a failure as ``argument --x:
  <problem>``; `smartbsp.cli` prints that as one line and exits with status 2.

``safe_name(text)`` makes free text (a world's ``name``) a single safe folder name. Limits shared by
the commands and the file formats are here too (docs/worlds.md, "Limits").
"""
import argparse
import math
import os
import re
import tempfile
from typing import Callable, Optional

from .errors import InputError

MAX_SEED = 2**32 - 1  # numpy, torch and Python's random all take seeds up to here
MAX_COORDINATE_M = 1000.0  # |x|, |y| of any start, goal or obstacle point, and any obstacle extent
MAX_SAMPLES = 1_000_000  # grids per dataset for evaluate and verify (25 floats each, 100 MB)
MAX_NAME = 100  # characters of a folder name made from a world's name


def _fail(what: Optional[str], problem: str):
    raise InputError(f"{what}: {problem}" if what else problem)


def _bounds_text(lo, hi, lo_open, hi_open) -> str:
    if lo is not None and hi is not None:
        return "in {}{:g}, {:g}{}".format("(" if lo_open else "[", lo, hi, ")" if hi_open else "]")
    if lo is not None:
        return "{} {:g}".format(">" if lo_open else ">=", lo)
    return "{} {:g}".format("<" if hi_open else "<=", hi)


def _out_of_bounds(x, lo, hi, lo_open, hi_open) -> bool:
    return ((lo is not None and (x <= lo if lo_open else x < lo))
            or (hi is not None and (x >= hi if hi_open else x > hi)))


def check_number(value, what: Optional[str], lo: Optional[float] = None, hi: Optional[float] = None,
                 lo_open: bool = False, hi_open: bool = False) -> float:
    """`value` as a finite float within the bounds (open or closed); a bool or string is refused."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        _fail(what, f"expected a number, got {type(value).__name__} {value!r}")
    try:
        x = float(value)
    except OverflowError:  # an int beyond float range
        x = math.inf
    if not math.isfinite(x):
        _fail(what, f"must be a finite number, got {value!r}")
    if _out_of_bounds(x, lo, hi, lo_open, hi_open):
        _fail(what, f"must be {_bounds_text(lo, hi, lo_open, hi_open)}, got {value!r}")
    return x


def check_int(value, what: Optional[str], lo: Optional[int] = None, hi: Optional[int] = None) -> int:
    """`value` as an int within [lo, hi]; a bool, float or string is refused."""
    if isinstance(value, bool) or not isinstance(value, int):
        _fail(what, f"expected an integer, got {type(value).__name__} {value!r}")
    if _out_of_bounds(value, lo, hi, False, False):
        _fail(what, f"must be {_bounds_text(lo, hi, False, False)}, got {value!r}")
    return int(value)


def check_seed(value, what: Optional[str]) -> int:
    return check_int(value, what, 0, MAX_SEED)


def _nearest_existing(path: str) -> str:
    folder = path
    while not os.path.exists(folder):
        parent = os.path.dirname(folder)
        if parent == folder:
            break
        folder = parent
    return folder


def _check_can_create_in(path: str, what: Optional[str], given: str) -> None:
    """`path` (absolute, not yet existing or a folder) can be created or written: its nearest
    existing ancestor is a folder we can write in (tried with a probe file, removed at once, since
    os.access says yes to root on read-only places)."""
    base = _nearest_existing(path)
    if not os.path.isdir(base):
        _fail(what, f"{given}: {base} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=base, prefix=".smartbsp-write-check-")
    except OSError as exc:
        _fail(what, f"{given}: cannot write in {base} ({exc.strerror or exc})")
    os.close(fd)
    os.unlink(probe)


def check_out_dir(path, what: Optional[str]) -> str:
    """An output folder: it exists as a folder, or can be created; refused at once otherwise."""
    given = os.fspath(path)
    if not given:
        _fail(what, "empty path")
    full = os.path.abspath(given)
    if os.path.exists(full) and not os.path.isdir(full):
        _fail(what, f"{given} exists and is not a folder")
    _check_can_create_in(full, what, given)
    return given


def check_out_file(path, what: Optional[str]) -> str:
    """An output file (written atomically: a temporary file beside it, then a rename): not a folder,
    and its folder exists or can be created, and is writable."""
    given = os.fspath(path)
    if not given or given.endswith(("/", os.sep)):
        _fail(what, f"{given!r} is not a file name")
    full = os.path.abspath(given)
    if os.path.isdir(full):
        _fail(what, f"{given} is a folder; give a file name")
    if os.path.exists(full) and not os.path.isfile(full):
        _fail(what, f"{given} exists and is not a regular file")
    _check_can_create_in(os.path.dirname(full), what, given)
    return given


_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(text, default: str = "world") -> str:
    """A single folder name from free text: runs of characters other than letters, digits, '.', '_'
    and '-' become '_', leading dots and underscores go (no '..', no hidden folder), at most
    MAX_NAME characters; `default` when nothing is left. "/tmp/x" -> "tmp_x", "../../x" -> "x"."""
    name = _UNSAFE.sub("_", str(text)).lstrip("._")[:MAX_NAME].rstrip("._")
    return name or default


# ---------------------------------------------------------------------------------------------
# argparse types


def argtype(check: Callable, *args, name: Optional[str] = None, **kwargs) -> Callable[[str], object]:
    """An argparse `type=` from a value check `check(text, what, *args, **kwargs)` that raises
    InputError: argparse then reports ``argument --opt: <problem>`` (exit status 2)."""
    def parse(text):
        try:
            return check(text, None, *args, **kwargs)
        except InputError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = name or getattr(check, "__name__", "value")
    return parse


def _parse_float(text, what, lo=None, hi=None, lo_open=False, hi_open=False) -> float:
    try:
        value = float(text)
    except ValueError:
        _fail(what, f"expected a number, got {text!r}")
    return check_number(value, what, lo, hi, lo_open, hi_open)


def _parse_int(text, what, lo=None, hi=None) -> int:
    try:
        value = int(text)
    except ValueError:
        _fail(what, f"expected an integer, got {text!r}")
    return check_int(value, what, lo, hi)


def real(lo: Optional[float] = None, hi: Optional[float] = None, lo_open: bool = False,
         hi_open: bool = False) -> Callable[[str], float]:
    """argparse type: a finite number within the bounds (`nan`, `inf` and `1e999` are refused)."""
    return argtype(_parse_float, lo, hi, lo_open, hi_open, name="number")


def integer(lo: Optional[int] = None, hi: Optional[int] = None) -> Callable[[str], int]:
    """argparse type: an integer within [lo, hi]."""
    return argtype(_parse_int, lo, hi, name="integer")


FINITE = real()
POSITIVE = real(0.0, lo_open=True)
NON_NEGATIVE = real(0.0)
FRACTION = real(0.0, 1.0, lo_open=True)  # (0, 1]
FOV_DEG = real(0.0, 360.0, lo_open=True)
COORDINATE = real(-MAX_COORDINATE_M, MAX_COORDINATE_M)  # a position in metres
SEED = integer(0, MAX_SEED)
COUNT = integer(1)  # how many of something: >= 1
OUT_DIR = argtype(check_out_dir, name="folder")
OUT_FILE = argtype(check_out_file, name="file")
