"""The `smartbsp` command line.

Each subcommand lives in its own module, imported only when that subcommand runs, so that
`smartbsp drive` on the car never imports training code and `--help` stays fast. A command
module provides `add_arguments(parser)` and `run(args) -> int` (the exit status), and a module
docstring whose first line is the command's one-line help.

Errors (docs/errors.md): bad input of any kind (an argument, a file, a field; `InputError` or an
argparse error) is one line and exit status 2; any other failure is one line naming the command
and what failed, exit status 1, with the traceback only under `--debug`; Ctrl-C exits with 130.
"""
import argparse
import importlib
import importlib.util
import logging
import sys

from .errors import EXIT_INVALID_INPUT, InputError

EXIT_FAILED = 1
EXIT_INTERRUPTED = 130
GLOBAL_FLAGS = ("-v", "--verbose", "--debug")  # accepted anywhere on the line
log = logging.getLogger("smartbsp")

# name -> module; kept in the order a user meets them.
COMMANDS = {
    "train": "training.cmd_train",
    "export": "training.cmd_export",
    "verify": "training.cmd_verify",
    "evaluate": "training.cmd_evaluate",
    "bench": "deploy.cmd_bench",
    "twin": "twin.cmd_twin",
    "hil": "twin.cmd_hil",
    "emulate": "twin.cmd_emulate",
    "drive": "deploy.cmd_drive",
    "ros": "deploy.cmd_ros",
    "replay": "deploy.cmd_replay",
}

def _available_commands():
    """Commands whose module exists in this installation (no placeholder commands are listed)."""
    found = {}
    for name, module in COMMANDS.items():
        try:
            spec = importlib.util.find_spec(module)
        except ModuleNotFoundError:
            spec = None
        if spec is not None:
            found[name] = module
    return found


def _summary(module_name: str) -> str:
    """First docstring line of a command module, read without importing it."""
    import ast

    spec = importlib.util.find_spec(module_name)
    with open(spec.origin, encoding="utf-8") as f:
        doc = ast.get_docstring(ast.parse(f.read())) or ""
    return doc.splitlines()[0] if doc else ""


class Parser(argparse.ArgumentParser):
    """argparse errors (a bad or missing argument) become InputError: one line, exit status 2,
    through `main`'s handler, instead of argparse's usage block."""

    def error(self, message):
        raise InputError(f"{self.prog}: {message} (see {self.prog} --help)")


def one_line(text) -> str:
    """A message on one line (YAML and onnxruntime errors span several)."""
    return " ".join(str(text).split())


def build_parser(commands) -> argparse.ArgumentParser:
    parser = Parser(
        prog="smartbsp",
        description="SmartBSP: learned B-spline local planner for the JetRacer. "
        "Train, export to ONNX, verify, evaluate, run in the PyBullet twin, drive the car.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("--debug", action="store_true", help="print the traceback of an unexpected failure")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in commands.items():
        sub.add_parser(name, help=_summary(module), add_help=False)
    return parser


def main(argv=None) -> int:
    """Run one command; returns the exit status (0 success, 1 failed or not reached, 2 bad input,
    130 interrupted). Nothing escapes as a traceback unless --debug is given."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    verbose = debug or "-v" in argv or "--verbose" in argv
    logging.basicConfig(level=logging.DEBUG if verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    name = next((a for a in argv if a not in GLOBAL_FLAGS), "")
    try:
        return _run(argv)
    except InputError as exc:
        log.error("%s", one_line(exc))
        return EXIT_INVALID_INPUT
    except KeyboardInterrupt:
        log.error("interrupted")
        return EXIT_INTERRUPTED
    except Exception as exc:  # noqa: BLE001 - the last line of defence: one clear line, not a traceback
        if debug:
            log.exception("smartbsp %s failed", name)  # the traceback
        else:
            log.error("smartbsp %s failed: %s: %s (run with --debug for the traceback)", name,
                      type(exc).__name__, one_line(exc))
        return EXIT_FAILED


def _run(argv) -> int:
    commands = _available_commands()
    rest = [a for a in argv if a not in GLOBAL_FLAGS]
    if not rest or rest[0] not in commands:
        parser = build_parser(commands)
        parser.parse_args(argv)  # prints help / raises InputError for an unknown command
        parser.print_help()
        return EXIT_INVALID_INPUT
    name, rest = rest[0], rest[1:]
    module = importlib.import_module(commands[name])
    parser = Parser(prog="smartbsp " + name, description=module.__doc__,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    module.add_arguments(parser)
    args = parser.parse_args(rest)
    return int(module.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
