"""The one training configuration (a frozen dataclass) and its named presets.

`paper` is the published schedule (Table 1 of the paper and the authors' code): batches of 10
grids, 3 epochs over 10,000 `authors` grids, Adam at 0.001 for actor and critic, clip 0.2, five
updates per batch, seed 7. `default` is the schedule this project ships (docs/training.md says
why it differs). Every field can be overridden from `smartbsp train`, the grid geometry too
(`fov_deg`, `range_m`: the sensor the actors are trained for, default the paper's 100 deg / 3 m;
`sectors`, `rings`: the grid's size, default the paper's 5 x 5).
"""
import dataclasses
import math
from dataclasses import dataclass

from smartbsp.cost import COST_PRESETS
from smartbsp.datasets import make_grids
from smartbsp.grid import GridSpec

from .networks import ACTOR_VARIANTS

SURROGATES = ("cost", "published")
LR_SCHEDULES = ("constant", "linear")


@dataclass(frozen=True)
class TrainConfig:
    """Hyperparameters of one PPO run that trains the actors (one per target sector) together."""

    seed: int = 7                    # dataset, initial weights, action sampling: everything
    dataset: str = "authors"         # training grids: authors, mixed or density:P (smartbsp.datasets)
    grids: int = 10000               # training grids, reused every epoch (shuffled per epoch)
    epochs: int = 3                  # passes over the training grids
    batch_size: int = 10             # grids per PPO batch (one sampled path per grid and actor)
    samples_per_grid: int = 1        # paths sampled per grid and actor in a batch (1 = the paper)
    updates: int = 5                 # gradient steps on each batch (the paper's n_updates_per_iteration)
    lr: float = 1e-3                 # Adam learning rate, actor and critic
    lr_schedule: str = "constant"    # constant, or linear decay to 0 over the run
    clip: float = 0.2                # PPO ratio clip epsilon
    entropy_coef: float = 0.0        # weight of the column-entropy bonus (0 = the paper)
    surrogate: str = "cost"          # "cost": the pessimistic bound for a cost; "published": the authors' min
    variant: str = "paper"           # actor variant: paper (final ReLU) or linear (training/networks.py)
    channels: int = 20               # actor hidden channels (20 = the paper's 381 parameters)
    layers: int = 2                  # actor 3x3 conv layers (2 = the paper)
    logit_penalty: float = 0.0       # weight of the actors' mean squared logit (0 = the paper)
    critic_channels: int = 10        # critic conv channels
    critic_hidden: int = 128         # critic hidden layer width
    cost: str = "paper"              # cost weights preset (smartbsp.cost.COST_PRESETS)
    fov_deg: float = 100.0           # grid geometry: the sensor's field of view (the paper's 100 deg) ...
    range_m: float = 3.0             # ... and range (the paper's 3.0 m); see `spec`
    sectors: int = 5                 # grid size: sectors (one actor each) ...
    rings: int = 5                   # ... and rings (the paper's 5 x 5)
    checkpoint_every: int = 500      # batches between resumable checkpoints

    def __post_init__(self):
        positive = ("grids", "epochs", "batch_size", "samples_per_grid", "updates", "channels", "layers",
                    "critic_channels", "critic_hidden", "checkpoint_every")
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if self.grids < self.batch_size:
            raise ValueError(f"grids ({self.grids}) must be at least batch_size ({self.batch_size})")
        if not 0.0 < self.lr < math.inf:
            raise ValueError(f"lr must be positive and finite, got {self.lr}")
        if not 0.0 < self.clip < 1.0:
            raise ValueError(f"clip must be in (0, 1), got {self.clip}")
        if not 0.0 <= self.entropy_coef < math.inf:  # written so that NaN fails too
            raise ValueError(f"entropy_coef must be >= 0 and finite, got {self.entropy_coef}")
        if not 0.0 <= self.logit_penalty < math.inf:
            raise ValueError(f"logit_penalty must be >= 0 and finite, got {self.logit_penalty}")
        if self.layers < 2:
            raise ValueError(f"layers must be at least 2, got {self.layers}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if self.surrogate not in SURROGATES:
            raise ValueError(f"surrogate must be one of {SURROGATES}, got {self.surrogate!r}")
        if self.variant not in ACTOR_VARIANTS:
            raise ValueError(f"variant must be one of {ACTOR_VARIANTS}, got {self.variant!r}")
        if self.cost not in COST_PRESETS:
            raise ValueError(f"cost must be one of {sorted(COST_PRESETS)}, got {self.cost!r}")
        make_grids(self.dataset, 0, 0)  # raises ValueError on an unknown dataset name
        for name in ("fov_deg", "range_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{name} must be a number, got {value!r}")
            object.__setattr__(self, name, float(value))  # 120 and 120.0 are one config (and one JSON)
        _ = self.spec  # raises ValueError on a geometry it refuses

    @property
    def spec(self) -> GridSpec:
        """The grid geometry the actors train for (cost table, held-out metrics, checkpoint.json)."""
        return GridSpec(fov_deg=self.fov_deg, range_m=self.range_m, sectors=self.sectors, rings=self.rings)

    @property
    def batches_per_epoch(self) -> int:
        """Full batches per epoch (a last partial batch is dropped, as a fixed batch shape is faster)."""
        return self.grids // self.batch_size

    @property
    def total_batches(self) -> int:
        return self.epochs * self.batches_per_epoch

    @property
    def total_updates(self) -> int:
        return self.total_batches * self.updates

    @property
    def grids_seen(self) -> int:
        """Grid visits over the run (per actor): epochs x the grids used per epoch."""
        return self.total_batches * self.batch_size

    def replace(self, **changes) -> "TrainConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, doc: dict) -> "TrainConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(doc) - names)
        if unknown:
            raise ValueError(f"unknown TrainConfig fields {unknown}")
        return cls(**doc)


PRESETS = {
    "paper": TrainConfig(),
    # docs/training.md: the linear variant (the paper's final ReLU kills whole actors), three conv
    # layers of 16 channels (every column sees all five rings), a small logit penalty (saturated
    # softmaxes stop learning), batches of 100 grids with 4 sampled paths each, 50,000 grids, lr
    # decaying to 0.
    "default": TrainConfig(variant="linear", layers=3, channels=16, logit_penalty=0.01, batch_size=100,
                           samples_per_grid=4, grids=50000, lr_schedule="linear", checkpoint_every=100),
}


def preset(name: str) -> TrainConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name]
