"""The `smartbsp` command line.

Each subcommand lives in its own module, imported only when that subcommand runs, so that
`smartbsp drive` on the car never imports training code and `--help` stays fast. A command
module provides `add_arguments(parser)` and `run(args) -> int` (the exit status), and a module
docstring whose first line is the command's one-line help.
"""
import argparse
import importlib
import importlib.util
import logging
import sys

from .errors import EXIT_INVALID_INPUT, InputError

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


def build_parser(commands) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="smartbsp",
        description="SmartBSP: learned B-spline local planner for the JetRacer. "
        "Train, export to ONNX, verify, evaluate, run in the PyBullet twin, drive the car.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in commands.items():
        sub.add_parser(name, help=_summary(module), add_help=False)
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = _available_commands()
    verbose = "-v" in argv or "--verbose" in argv
    argv_wo_verbose = [a for a in argv if a not in ("-v", "--verbose")]
    if not argv_wo_verbose or argv_wo_verbose[0] not in commands:
        parser = build_parser(commands)
        parser.parse_args(argv)  # prints help / unknown-command errors
        parser.print_help()
        return EXIT_INVALID_INPUT
    name, rest = argv_wo_verbose[0], argv_wo_verbose[1:]
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s"
    )
    module = importlib.import_module(commands[name])
    parser = argparse.ArgumentParser(prog="smartbsp " + name, description=module.__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    module.add_arguments(parser)
    args = parser.parse_args(rest)
    try:
        return int(module.run(args) or 0)
    except InputError as exc:
        logging.getLogger("smartbsp").error("%s", exc)
        return EXIT_INVALID_INPUT


if __name__ == "__main__":
    sys.exit(main())
