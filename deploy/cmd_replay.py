"""Replay a run log: plan every logged cycle again and report where the decision differs.

  smartbsp replay LOG [--models DIR | --planner exact] [--out DIR]

LOG is an MCAP run log of `smartbsp drive`, `hil` or `twin run` (run.mcap beside
result.json). Every planning cycle is planned again from the exact points and goal the planner
got, with the planner configuration the run used and either the run's own models (default), the
models in DIR, or the exact planner, and compared with the logged decision: source, chosen path,
collision, cost. With the run's own models nothing differs; with a new model set it says, before
the models go on the car, in which logged situations they would have decided otherwise.

Writes OUT/replay.json (summary and every differing cycle, logged against replayed) and
OUT/replay.png (OUT defaults to a folder `replay` beside LOG). A log cut short by a crash is
replayed up to where it ends. Exit status: 0 no cycle differs, 1 some do, 2 invalid input.
See docs/logs.md.
"""
import logging
import os

log = logging.getLogger("smartbsp.replay")


def add_arguments(parser) -> None:
    from smartbsp import validate as v

    parser.add_argument("log", metavar="LOG", help="MCAP run log (run.mcap)")
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--models", metavar="DIR", help="models folder to replay with (default: the run's own)")
    which.add_argument("--planner", choices=["exact"], help="replay with the exact planner (all 625 paths)")
    parser.add_argument("--providers", default="CPUExecutionProvider", help="onnxruntime providers, comma-separated")
    parser.add_argument("--out", metavar="DIR", type=v.OUT_DIR, help="output folder (default: replay/ beside LOG)")


def run(args) -> int:
    from smartbsp.validate import check_out_dir

    from .replay import replay, write_replay

    out = check_out_dir(args.out or os.path.join(os.path.dirname(os.path.abspath(args.log)), "replay"),
                        "output folder")  # before the replay, not after it
    report = replay(args.log, args.models, args.planner == "exact", [p for p in args.providers.split(",") if p])
    data = write_replay(report, out)
    log.info("replay of %s (%s%s) with %s%s: %d of %d cycles differ %s%s -> %s", args.log, data["logged_planner"],
             " " + data["logged_models"] if data["logged_models"] else "", data["planner"],
             " " + data["models"] if data["models"] else "", data["differing_cycles"], data["cycles"],
             {k: v for k, v in data["by_field"].items() if v}, "" if data["log_complete"] else
             " (the log was cut short: replayed up to where it ends)", out)
    for change, n in data["source_changes"].items():
        log.info("  source %s: %d cycles", change, n)
    return 0 if data["differing_cycles"] == 0 else 1
