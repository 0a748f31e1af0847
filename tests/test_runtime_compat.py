"""The on-vehicle runtime (smartbsp/ and deploy/) imports neither torch nor scipy nor onnx, and runs
on the Jetson's oldest stack: Python 3.8, numpy 1.19, onnxruntime 1.10 (.ci/run builds that venv
from docker/requirements-jetson.txt and names it in SMARTBSP_PY38_PYTHON)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

SMOKE = r'''
import json, math, sys
import numpy as np
import onnxruntime
from deploy.actors import DEFAULT_MODELS, load_actors
from deploy.bridge.jetracer_protocol import FrameDecoder, encode_velocity
from deploy.drive import drive
from deploy.lidar.protocol import SampleDecoder, encode_sample
from deploy.navigator import Navigator
from deploy.planner import Planner
from deploy.tracker import PurePursuitTracker
from smartbsp.datasets import make_grids
from smartbsp.grid import GridSpec, scan_to_points

actors = load_actors(DEFAULT_MODELS, GridSpec())
probs = actors.probs(make_grids("mixed", 64, 0))
planner = Planner(actors)
ranges = np.full(360, np.nan)
ranges[175:185] = 1.8  # an obstacle straight ahead, in ring 2
points = scan_to_points(ranges, -math.pi, 2 * math.pi / 360)
plan = planner.plan(points, (5.0, 0.0))
nav = Navigator(planner, PurePursuitTracker(), (5.0, 0.0))
cmd = nav.update((0.0, 0.0, 0.0), 0.02, points)
import os
from deploy.replay import replay
from deploy.runlog import RunLog, read_log
other_log = os.environ.get("SMOKE_REPLAY")  # a log another interpreter wrote, replayed here
log_path = os.environ["SMOKE_LOG"]
with RunLog(log_path, run={"command": "smoke"}) as runlog:
    logged_nav = Navigator(runlog.watch(Planner(actors)), PurePursuitTracker(), (5.0, 0.0))  # fresh, as replay
    runlog.tick((0.0, 0.0, 0.0), logged_nav.update((0.0, 0.0, 0.0), 0.02, points), logged_nav, points)
contents = read_log(log_path)
frames = FrameDecoder().feed(b"\x00garbage" + encode_velocity(0.3, 0.0, 0.5))
samples = SampleDecoder().feed(b"".join(encode_sample(i == 0, 40, i, 1000.0) for i in range(8)))
print(json.dumps({
    "python": list(sys.version_info[:2]), "numpy": np.__version__, "onnxruntime": onnxruntime.__version__,
    "heavy": sorted({"torch", "scipy", "onnx", "pybullet", "matplotlib"} & set(sys.modules)),
    "probs": probs.tolist(), "source": plan.source, "ok": plan.ok, "speed": cmd.speed,
    "frames": len(frames), "samples": len(samples),
    "log": sorted({m.topic for m in contents.messages}), "log_complete": contents.complete,
    "log_source": contents.topic("/planner/cycle")[0].data["source"], "nav_source": logged_nav.plan.source,
    "replay_differing": len(replay(other_log or log_path).differing),
}))
'''


def run_smoke(python, log_path, replay_log=None):
    env = dict(os.environ, PYTHONPATH=str(ROOT), SMOKE_LOG=str(log_path), SMOKE_REPLAY=str(replay_log or ""))
    res = subprocess.run([python, "-c", SMOKE], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def here_log(tmp_path_factory):
    return tmp_path_factory.mktemp("smoke") / "run.mcap"


@pytest.fixture(scope="module")
def here(here_log):
    return run_smoke(sys.executable, here_log)


def test_runtime_imports_no_torch_scipy_or_onnx(here):
    assert here["heavy"] == []
    assert here["ok"] and here["source"] in ("actor", "fallback_target") and here["speed"] > 0
    assert here["frames"] == 1 and here["samples"] == 8
    # the navigator aims at its route's point, not the goal: its plan, not the direct call's, is logged
    assert here["log_complete"] and here["log_source"] == here["nav_source"] and here["replay_differing"] == 0
    assert {"/tf", "/scan", "/planner/cycle", "/cmd"} <= set(here["log"])


@pytest.mark.skipif(not os.environ.get("SMARTBSP_PY38_PYTHON"),
                    reason="set SMARTBSP_PY38_PYTHON to a Python 3.8 venv with docker/requirements-jetson.txt "
                           "(.ci/run does)")
def test_runtime_on_the_jetson_stack(here, here_log, tmp_path):
    # its own run log, and a replay of the one this interpreter wrote: the same decisions on both stacks
    old = run_smoke(os.environ["SMARTBSP_PY38_PYTHON"], tmp_path / "run.mcap", here_log)
    assert old["python"] == [3, 8] and old["numpy"].startswith("1.19") and old["onnxruntime"].startswith("1.10")
    assert old["heavy"] == []
    np.testing.assert_allclose(old["probs"], here["probs"], atol=1e-6)  # same models, same numbers
    assert (old["source"], old["ok"], old["speed"], old["frames"], old["samples"]) == (
        here["source"], here["ok"], here["speed"], here["frames"], here["samples"])
    assert (old["log"], old["log_complete"], old["log_source"]) == (here["log"], here["log_complete"],
                                                                    here["log_source"])  # mcap 1.5 on 3.8
    assert old["replay_differing"] == 0
