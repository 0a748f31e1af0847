"""Training of the actors: `train(cfg, out_dir) -> Path` (the checkpoints folder).

All actors (one per target sector: five on the paper's grid) train at once as one `ActorBank` with
one `CriticBank`, on the same grids, each with its own sampled paths, advantages and losses; one
Adam step per update serves all of them (Adam is element-wise, so the sum of the losses trains each
actor as its own optimizer would). Per batch:

1. actor and critic forward (with autograd) on the batch's grids; sample S paths per grid and
   actor from the detached column distributions; their log-probabilities are the "old" ones;
2. costs from the path tables (`ppo.CostTable.build`); advantage = cost - critic estimate, normalised per actor;
3. `updates` Adam steps on clipped-surrogate + critic MSE (- entropy bonus, + logit penalty:
   docs/training.md says why it matters); the first step reuses
   the forward of step 1, which is the same computation.

Every `checkpoint_every` batches the full state (weights, Adam moments, the sampling generator,
progress, the training curve) is written atomically to `train_state.pt`, and the actors to the
folder, so an interrupted run resumes from there (`torch.load(weights_only=True)`) to exactly the
result of an uninterrupted one. When done, the actors and checkpoint.json (config, seed, versions,
metrics) are written and the resumable state is removed (keep it with `keep_state=True`).
"""
import logging
import platform
import time
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import torch

from smartbsp.cost import CostWeights
from smartbsp.datasets import make_grids
from smartbsp.errors import InputError
from smartbsp.evaluation import actor_planner, evaluate
from smartbsp.grid import GridSpec
from smartbsp.spans import paths_for

from . import checkpoints
from .bank import ActorBank, CriticBank
from .config import TrainConfig
from .ppo import (
    SURROGATE_LOSSES,
    CostTable,
    column_entropy,
    column_log_probs,
    normalise,
    path_log_prob,
    sample_choices,
)

log = logging.getLogger("smartbsp.train")

STATE = "train_state.pt"
CURVE_POINTS = 200  # the training curve in checkpoint.json: mean cost over this many equal windows
EVAL_SEED = 1       # held-out grids for the metrics written with the weights (training seeds differ)


def _seed_for(seed: int, stream: int) -> int:
    """An independent 63-bit seed for random stream `stream` of a run seeded `seed`."""
    return int(np.random.SeedSequence([seed, stream]).generate_state(2, dtype=np.uint64)[0] >> np.uint64(1))


def epoch_order(cfg: TrainConfig, epoch: int) -> np.ndarray:
    """The order of the training grids in `epoch` (a function of seed and epoch, so resumable)."""
    return np.random.default_rng([cfg.seed, 3, epoch]).permutation(cfg.grids)


def versions() -> dict:
    from importlib import metadata

    try:
        smartbsp_version = metadata.version("smartbsp")
    except metadata.PackageNotFoundError:
        smartbsp_version = "unknown"
    return {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__,
            "smartbsp": smartbsp_version}


class _Run:
    """The mutable state of one training run (models, optimizer, generator, progress)."""

    def __init__(self, cfg: TrainConfig):
        self.cfg = cfg
        init = torch.Generator().manual_seed(_seed_for(cfg.seed, 1))
        spec = cfg.spec
        self.actor = ActorBank(cfg.variant, cfg.channels, spec.sectors, init, cfg.layers)
        self.critic = CriticBank(cfg.critic_channels, cfg.critic_hidden, spec.sectors, init, spec.cells)
        self.params = list(self.actor.parameters()) + list(self.critic.parameters())
        self.optim = torch.optim.Adam(self.params, lr=cfg.lr, fused=True)
        self.sampler = torch.Generator().manual_seed(_seed_for(cfg.seed, 2))
        self.done = 0  # batches completed
        self.curve = torch.zeros(cfg.total_batches, spec.sectors, dtype=torch.float64)

    def state_dict(self) -> dict:
        return {"config": self.cfg.to_dict(), "done": self.done, "actor": self.actor.state_dict(),
                "critic": self.critic.state_dict(), "optim": self.optim.state_dict(),
                "sampler": self.sampler.get_state(), "curve": self.curve[:self.done].clone()}

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.optim.load_state_dict(state["optim"])
        self.sampler.set_state(state["sampler"])
        self.done = int(state["done"])
        self.curve[:self.done] = state["curve"]


def _batch_step(run: _Run, table: CostTable, grids_t: torch.Tensor, ids: torch.Tensor) -> torch.Tensor:
    """One PPO batch on grids `ids`; returns the batch's mean cost per actor [K]."""
    cfg = run.cfg
    actors = run.actor.actors
    x = grids_t[ids]  # [N, 1, S, R]
    surrogate = SURROGATE_LOSSES[cfg.surrogate]
    logits = run.actor.logits(x)  # [N, K, S, R]
    col_logp = column_log_probs(logits)  # [N, K, R-1, S]
    value = run.critic(x)  # [N, K]
    choices = sample_choices(col_logp, cfg.samples_per_grid, run.sampler)
    cost = table.costs(ids, choices)  # [N, K, samples]
    logp = path_log_prob(col_logp, choices)
    old_logp = logp.detach()
    advantage = normalise(cost - value.detach().unsqueeze(-1))
    for update in range(cfg.updates):
        if update > 0:
            logits = run.actor.logits(x)
            col_logp = column_log_probs(logits)
            value = run.critic(x)
            logp = path_log_prob(col_logp, choices)
        ratio = torch.exp(logp - old_logp)
        actor_loss = surrogate(ratio, advantage, cfg.clip) * actors  # mean over batch, summed over actors
        critic_loss = (value.unsqueeze(-1) - cost).pow(2).mean() * actors
        loss = actor_loss + critic_loss
        if cfg.entropy_coef > 0.0:
            loss = loss - cfg.entropy_coef * column_entropy(col_logp).mean() * actors
        if cfg.logit_penalty > 0.0:
            loss = loss + cfg.logit_penalty * logits.pow(2).mean() * actors
        run.optim.zero_grad(set_to_none=True)
        loss.backward()
        run.optim.step()
    return cost.mean(dim=(0, 2)).double()


def _curve_summary(curve: np.ndarray, points: int = CURVE_POINTS) -> dict:
    """The per-batch mean cost [B, K] averaged over at most `points` equal windows."""
    b = len(curve)
    edges = np.unique(np.linspace(0, b, min(points, b) + 1).round().astype(int))
    means = [curve[lo:hi].mean(axis=0) for lo, hi in zip(edges[:-1], edges[1:])]
    return {"batch_end": [int(e) for e in edges[1:]],
            "mean_cost": [[round(float(v), 3) for v in m] for m in means],
            "description": "mean cost per batch of each actor (target 0..S-1), averaged over windows "
                           "of batches ending at batch_end"}


def quick_metrics(actors, grids: int = 2000, seed: int = EVAL_SEED, cost: str = "paper",
                  spec: GridSpec = GridSpec()) -> dict:
    """Success per actor on `grids` held-out `authors` grids of geometry `spec` (a summary stored
    with the weights)."""
    paths = paths_for(spec, CostWeights.preset(cost))

    @torch.no_grad()
    def probs(g):
        x = torch.from_numpy(np.ascontiguousarray(g, dtype=np.float32)).reshape((-1, 1) + spec.shape)
        return torch.stack([a(x) for a in actors], dim=1).numpy()

    res = evaluate(actor_planner(probs), make_grids("authors", grids, seed, spec), paths)
    return {"dataset": "authors", "grids": grids, "seed": seed,
            "success_rate": [round(a["success_rate"], 5) for a in res["actors"]],
            "mean_cost_gap": [round(a["mean_cost_gap"], 4) for a in res["actors"]]}


def _meta(cfg: TrainConfig, run: _Run, complete: bool, seconds: float, extra: Optional[dict]) -> dict:
    curve = run.curve[:run.done].numpy()
    doc = {"complete": complete, "config": cfg.to_dict(), "seed": cfg.seed, "versions": versions(),
           "grid": cfg.spec.to_dict(), "cost": CostWeights.preset(cfg.cost).to_dict(),
           "progress": {"batches_done": run.done, "batches_total": cfg.total_batches,
                        "train_seconds": round(seconds, 2)},
           "metrics": {"curve": _curve_summary(curve) if len(curve) else None}}
    if extra:
        doc.update(extra)
    return doc


def _write_state(out: Path, run: _Run) -> None:
    checkpoints.atomic_torch_save(run.state_dict(), out / STATE)


def _same_config(doc, cfg: TrainConfig) -> bool:
    """Whether a stored config is `cfg` (a field added since it was written takes its default)."""
    try:
        return TrainConfig.from_dict(doc) == cfg
    except (TypeError, ValueError, AttributeError, KeyError):
        return False


def _prepare(cfg: TrainConfig, out: Path, restart: bool) -> Optional[dict]:
    """The state to resume from, if any; refuses to mix runs of different configs in one folder."""
    state_path = out / STATE
    meta_path = out / checkpoints.META
    if restart:
        state_path.unlink(missing_ok=True)
        return None
    if state_path.is_file():
        try:
            state = torch.load(state_path, map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - truncated, foreign or garbage: torch raises many types
            raise InputError(f"{state_path}: not a resumable training state ({type(exc).__name__}); "
                             "use another --out, or --restart to discard it") from None
        if not isinstance(state, dict) or not isinstance(state.get("config"), dict):
            raise InputError(f"{state_path}: not a resumable training state (no config); "
                             "use another --out, or --restart to discard it")
        if not _same_config(state["config"], cfg):
            raise InputError(f"{state_path}: an unfinished run with another config is here; "
                             "use another --out, or --restart to discard it")
        return state
    if meta_path.is_file():

        doc = checkpoints.read_meta(out)
        if not _same_config(doc.get("config"), cfg) or not doc.get("complete"):
            raise InputError(f"{meta_path}: another run's checkpoints are here; "
                             "use another --out, or --restart to overwrite them")
        return {"complete": True}
    return None


def train(cfg: TrainConfig, out_dir, *, progress: bool = False, restart: bool = False,
          keep_state: bool = False, eval_grids: int = 2000,
          on_batch: Optional[Callable[[int], None]] = None, extra_meta: Optional[dict] = None,
          threads: Optional[int] = 1) -> Path:
    """Train the actors with `cfg`, writing a checkpoints folder at `out_dir`; returns it.

    Resumes from `out_dir/train_state.pt` when an interrupted run of the same config left one
    (a finished run of the same config is returned as is). `on_batch(batches_done)` is called
    after every batch (tests interrupt a run from it). `eval_grids` held-out `authors` grids
    (seed 1) are scored at the end and stored in checkpoint.json (0 to skip). `threads` torch CPU
    threads are used during the run (default 1, the fastest for these tiny tensors, and the only
    sane choice on a shared machine: more threads spin against each other); None leaves torch's.
    """
    if threads is None:
        return _train(cfg, out_dir, progress, restart, keep_state, eval_grids, on_batch, extra_meta)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return _train(cfg, out_dir, progress, restart, keep_state, eval_grids, on_batch, extra_meta)
    finally:
        torch.set_num_threads(before)


def _train(cfg, out_dir, progress, restart, keep_state, eval_grids, on_batch, extra_meta) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    state = _prepare(cfg, out, restart)
    if state is not None and state.get("complete"):
        log.info("%s already holds a finished run of this config", out)
        return out
    spec = cfg.spec
    grids = make_grids(cfg.dataset, cfg.grids, cfg.seed, spec)
    table = CostTable.build(paths_for(spec, CostWeights.preset(cfg.cost)), grids)
    grids_t = torch.from_numpy(grids).reshape((-1, 1) + spec.shape)
    run = _Run(cfg)
    if state is not None:
        run.load_state_dict(state)
        log.info("resuming %s at batch %d of %d", out, run.done, cfg.total_batches)
    bpe = cfg.batches_per_epoch
    t0 = time.perf_counter()
    order, order_epoch = None, -1
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.total_batches, initial=run.done, unit="batch", smoothing=0.05,
                   desc=f"{spec.sectors} actors, {spec.sectors}x{spec.rings} grid")
    try:
        while run.done < cfg.total_batches:
            epoch, pos = divmod(run.done, bpe)
            if epoch != order_epoch:
                order, order_epoch = torch.from_numpy(epoch_order(cfg, epoch)), epoch
            if cfg.lr_schedule == "linear":
                for group in run.optim.param_groups:
                    group["lr"] = cfg.lr * (1.0 - run.done / cfg.total_batches)
            ids = order[pos * cfg.batch_size:(pos + 1) * cfg.batch_size]
            run.curve[run.done] = _batch_step(run, table, grids_t, ids)
            run.done += 1
            if bar is not None:
                bar.update(1)
                if run.done % 50 == 0:
                    bar.set_postfix(cost=f"{run.curve[max(0, run.done - 50):run.done].mean():.1f}")
            if run.done % cfg.checkpoint_every == 0 and run.done < cfg.total_batches:
                _write_state(out, run)
                checkpoints.save_actors(out, run.actor.to_actors(),
                                        _meta(cfg, run, False, time.perf_counter() - t0, extra_meta))
            if on_batch is not None:
                on_batch(run.done)
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    actors = run.actor.to_actors()
    meta = _meta(cfg, run, True, seconds, extra_meta)
    if eval_grids > 0:
        meta["metrics"]["heldout"] = quick_metrics(actors, eval_grids, cost=cfg.cost, spec=cfg.spec)
    checkpoints.save_actors(out, actors, meta)
    if keep_state:
        _write_state(out, run)
    else:
        (out / STATE).unlink(missing_ok=True)
    log.info("trained %d actors in %.1f s (%d batches, %.0f grids/s per actor)", spec.sectors, seconds,
             cfg.total_batches, cfg.grids_seen / max(seconds, 1e-9))
    return out
