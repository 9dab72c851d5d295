"""The optimisation settings every training takes (TrainConfig), as a run's identity records them,
and the step count of a number of epochs."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

from mvpdata.train.dist import world


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings. Defaults: 3D-MVP's pretraining (AdamW, lr 1e-4, weight decay 0.01,
    batch 3); warm-up and decay as RVT's (warm-up then cosine)."""

    steps: int = 1000
    batch_size: int = 3
    lr: float = 1e-4
    min_lr: float = 1e-6
    warmup: int = 100
    weight_decay: float = 0.01
    beta1: float = 0.9
    beta2: float = 0.95
    grad_clip: float = 1.0
    optimizer: str = "adamw"  # or "lamb" (RVT)
    #: "absolute", or "per_sample": lr and min_lr are multiplied by the batch size (RVT's rule)
    lr_scale: str = "absolute"
    #: the cosine's period: "after_warmup" (ends at min_lr on the last step) or "total" (RVT:
    #: CosineAnnealingLR with T_max = all steps, started after the warm-up)
    cosine_span: str = "after_warmup"
    seed: int = 0
    eval_every: int = 100
    eval_batches: int = 4
    ckpt_every: int = 100
    log_every: int = 10
    precision: str = "fp32"  # or "bf16": the loss under torch.autocast (AMX on recent Xeons, tensor cores on GPUs)
    #: multiplies lr and min_lr for the parameters fit() is told are pretrained (a finetuned encoder's),
    #: so that they move more gently than the freshly drawn ones; 1: one rate for all
    pretrained_lr_scale: float = 1.0

    def __post_init__(self):
        for name in ("steps", "batch_size", "eval_every", "ckpt_every", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1 (got {getattr(self, name)})")
        if self.optimizer not in ("adamw", "lamb"):
            raise ValueError(f"optimizer {self.optimizer!r}: choose adamw or lamb")
        if self.lr_scale not in ("absolute", "per_sample"):
            raise ValueError(f"lr_scale {self.lr_scale!r}: choose absolute or per_sample")
        if self.cosine_span not in ("after_warmup", "total"):
            raise ValueError(f"cosine_span {self.cosine_span!r}: choose after_warmup or total")
        if self.warmup < 0 or self.grad_clip < 0 or self.weight_decay < 0:
            raise ValueError("warmup, grad_clip and weight_decay must not be negative")
        if self.precision not in ("fp32", "bf16"):
            raise ValueError(f"precision {self.precision!r}: choose fp32 or bf16")
        if self.lr <= 0 or self.min_lr < 0 or self.min_lr > self.lr:
            raise ValueError(f"need 0 <= min_lr <= lr and lr > 0 (got lr {self.lr}, min_lr {self.min_lr})")
        if not self.pretrained_lr_scale > 0:
            raise ValueError(f"pretrained_lr_scale must be positive (got {self.pretrained_lr_scale})")

    def to_dict(self) -> dict:
        d = asdict(self)
        if d["pretrained_lr_scale"] == 1.0:  # runs made before the setting existed keep their identity
            del d["pretrained_lr_scale"]
        return d


def train_identity(cfg: TrainConfig) -> dict:
    """cfg as a run's identity records it: its settings with batch_size the global batch
    (per-process batch x processes), which decides the training; how it is split over processes
    does not, so a run resumes exactly under any split of the same global batch."""
    d = cfg.to_dict()
    d["batch_size"] = cfg.batch_size * world()[1]
    return d


def with_epochs(cfg: TrainConfig, epochs: float | None, n_samples: int, processes: int | None = None) -> TrainConfig:
    """cfg with steps = ceil(epochs * n_samples / (batch_size * processes)) when epochs is given:
    a step takes the global batch (processes: this run's, by default world()'s)."""
    if epochs is None:
        return cfg
    if epochs <= 0:
        raise ValueError(f"epochs must be positive (got {epochs})")
    w = world()[1] if processes is None else processes
    return replace(cfg, steps=max(1, math.ceil(epochs * n_samples / (cfg.batch_size * w))))
