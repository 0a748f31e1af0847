"""The shipped actors (training/pretrained) load, match the default preset, and plan well."""
from pathlib import Path

from smartbsp.datasets import make_grids
from smartbsp.evaluation import actor_planner, evaluate
from smartbsp.paths import PathSet
from training.checkpoints import load_actors, load_policy
from training.config import TrainConfig, preset

PRETRAINED = Path(__file__).resolve().parents[2] / "training" / "pretrained"


def test_pretrained_is_the_default_preset_seed_7():
    actors, meta = load_actors(PRETRAINED)
    assert len(actors) == 5 and meta["complete"] is True
    assert TrainConfig.from_dict(meta["config"]) == preset("default").replace(seed=7)
    assert not (PRETRAINED / "train_state.pt").exists()


def test_pretrained_actors_avoid_obstacles_on_held_out_grids():
    res = evaluate(actor_planner(load_policy(PRETRAINED)), make_grids("authors", 2000, 1), PathSet())
    rates = [a["success_rate"] for a in res["actors"]]
    assert min(rates) > 0.96, rates  # measured 97.7-99.4% on these grids
