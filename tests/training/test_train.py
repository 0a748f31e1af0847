"""Tiny training runs: files, determinism, resuming after an interruption, load_policy, learning."""
import json

import numpy as np
import pytest
import torch

from smartbsp.cli import main
from smartbsp.datasets import make_grids
from smartbsp.paths import PathSet, choice_index, probs_to_choices
from training.bank import ActorBank
from training.checkpoints import load_actors, load_policy
from training.config import PRESETS, TrainConfig, preset
from training.train import STATE, _seed_for, train

TINY = TrainConfig(grids=300, epochs=2, batch_size=10, checkpoint_every=7)


class Interrupt(Exception):
    pass


def _weights(folder):
    actors, _ = load_actors(folder)
    return [{k: v.clone() for k, v in a.state_dict().items()} for a in actors]


def _same(a, b):
    return all(torch.equal(x[k], y[k]) for x, y in zip(a, b) for k in x)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    return train(TINY, tmp_path_factory.mktemp("tiny"), eval_grids=200)


def test_run_writes_checkpoint_json_and_five_actors(tiny_run):
    meta = json.loads((tiny_run / "checkpoint.json").read_text())
    assert meta["format"] == "smartbsp.checkpoints/1" and meta["complete"] is True
    assert [a["path"] for a in meta["actors"]] == [f"actor_{k}.pt" for k in range(5)]
    assert all((tiny_run / f"actor_{k}.pt").is_file() for k in range(5))
    assert not (tiny_run / STATE).exists()
    assert TrainConfig.from_dict(meta["config"]) == TINY and meta["seed"] == TINY.seed
    assert {"python", "torch", "numpy", "smartbsp"} <= set(meta["versions"])
    curve = meta["metrics"]["curve"]
    assert curve["batch_end"][-1] == TINY.total_batches and len(curve["mean_cost"][0]) == 5
    assert len(meta["metrics"]["heldout"]["success_rate"]) == 5


def test_same_seed_same_weights_other_seed_other_weights(tiny_run, tmp_path):
    again = train(TINY, tmp_path / "again", eval_grids=0)
    assert _same(_weights(tiny_run), _weights(again))
    other = train(TINY.replace(seed=8), tmp_path / "other", eval_grids=0)
    assert not _same(_weights(tiny_run), _weights(other))


def test_interrupted_run_resumes_to_the_uninterrupted_result(tiny_run, tmp_path):
    out = tmp_path / "interrupted"

    def stop(done):
        if done == 17:  # the last checkpoint was at batch 14
            raise Interrupt

    with pytest.raises(Interrupt):
        train(TINY, out, on_batch=stop, eval_grids=200)
    assert (out / STATE).is_file()
    state = torch.load(out / STATE, weights_only=True)
    assert state["done"] == 14
    partial = json.loads((out / "checkpoint.json").read_text())
    assert partial["complete"] is False and partial["progress"]["batches_done"] == 14
    load_policy(out)  # a partial folder is already usable
    train(TINY, out, eval_grids=200)
    assert _same(_weights(tiny_run), _weights(out))
    a = json.loads((tiny_run / "checkpoint.json").read_text())["metrics"]
    b = json.loads((out / "checkpoint.json").read_text())["metrics"]
    assert a["curve"] == b["curve"] and a["heldout"] == b["heldout"]


def test_other_config_in_same_folder_is_refused_unless_restart(tiny_run, tmp_path):
    from smartbsp.errors import InputError

    out = tmp_path / "run"
    train(TINY, out, eval_grids=0)
    with pytest.raises(InputError):
        train(TINY.replace(lr=0.002), out, eval_grids=0)
    train(TINY.replace(lr=0.002), out, eval_grids=0, restart=True)


def test_load_policy_matches_the_bank(tiny_run):
    probs = load_policy(tiny_run)
    grids = make_grids("mixed", 50, 3)
    p = probs(grids)
    assert p.shape == (50, 5, 5, 5)
    np.testing.assert_allclose(p.sum(axis=2), 1.0, atol=1e-5)
    bank = ActorBank.from_actors(load_actors(tiny_run)[0])
    with torch.no_grad():
        ref = bank(torch.from_numpy(grids).reshape(-1, 1, 5, 5)).numpy()
    # one actor at a time against the grouped convolutions of the bank: the same float32 sums in
    # another order (seen: 1.25e-6 on a probability of 0.4)
    np.testing.assert_allclose(p, ref, atol=1e-5)


def test_training_lowers_the_mean_cost(tmp_path):
    """Mean argmax-path cost on held-out grids: the untrained actors vs 2 epochs on 1,000 grids."""
    cfg = preset("paper").replace(grids=1000, epochs=2, variant="linear")
    out = train(cfg, tmp_path / "learn", eval_grids=0)
    paths = PathSet()
    grids = make_grids("authors", 2000, 1)

    def mean_cost(actors):
        with torch.no_grad():
            x = torch.from_numpy(grids).reshape(-1, 1, 5, 5)
            idx = choice_index(probs_to_choices(torch.stack([a(x) for a in actors], 1).numpy())).T
        return float(np.mean([paths.cost_of(grids, idx[k], k)[0].mean() for k in range(5)]))

    init = ActorBank(cfg.variant, cfg.channels, 5, torch.Generator().manual_seed(_seed_for(cfg.seed, 1)))
    before, after = mean_cost(init.to_actors()), mean_cost(load_actors(out)[0])
    assert after < 0.5 * before, (before, after)


def test_presets_and_cli_overrides(tmp_path):
    assert PRESETS["paper"] == TrainConfig(seed=7, dataset="authors", grids=10000, epochs=3, batch_size=10,
                                           updates=5, lr=1e-3, clip=0.2, variant="paper")
    out = tmp_path / "cli"
    status = main(["train", "--out", str(out), "--preset", "paper", "--grids", "100", "--epochs", "1",
                   "--variant", "linear", "--seed", "3", "--no-progress", "--eval-grids", "0"])
    assert status == 0
    meta = json.loads((out / "checkpoint.json").read_text())
    assert meta["config"]["variant"] == "linear" and meta["config"]["grids"] == 100 and meta["seed"] == 3
    assert meta["variant"] == "linear" and meta["preset"] == "paper"
    res = tmp_path / "eval.json"
    assert main(["evaluate", "--checkpoints", str(out), "--samples", "200", "--json", str(res)]) == 0
    doc = json.loads(res.read_text())
    assert len(doc["datasets"]["authors"]["actors"]) == 5
    assert main(["train", "--out", str(out), "--grids", "5", "--no-progress"]) == 2  # grids < batch_size


def _max_logit(folder, grids):
    actors, _ = load_actors(folder)
    with torch.no_grad():
        x = torch.from_numpy(grids).reshape(-1, 1, 5, 5)
        return max(float(a.logits(x).abs().max()) for a in actors)


def test_three_layer_actors_and_the_logit_penalty(tmp_path):
    """A 3-layer run round-trips through its checkpoints and CLI flags; the penalty bounds the logits."""
    status = main(["train", "--out", str(tmp_path / "pen"), "--preset", "paper", "--variant", "linear",
                   "--layers", "3", "--channels", "8", "--grids", "400", "--epochs", "2", "--lr", "0.01",
                   "--logit-penalty", "0.05", "--no-progress", "--eval-grids", "0"])
    assert status == 0
    actors, meta = load_actors(tmp_path / "pen")
    assert meta["layers"] == 3 and all(a.layers == 3 and a.channels == 8 for a in actors)
    assert meta["config"]["logit_penalty"] == 0.05
    free = TrainConfig(grids=400, epochs=2, lr=0.01, variant="linear", layers=3, channels=8)
    train(free, tmp_path / "free", eval_grids=0)
    grids = make_grids("mixed", 2000, 1)
    # same seed, same grids, same samples: only the penalty differs
    assert _max_logit(tmp_path / "pen", grids) < 0.5 * _max_logit(tmp_path / "free", grids)
    with pytest.raises(ValueError, match="layers"):
        TrainConfig(layers=1)
    with pytest.raises(ValueError, match="logit_penalty"):
        TrainConfig(logit_penalty=-1.0)
