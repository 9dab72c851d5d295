"""The optimisers and the schedule: AdamW (3D-MVP's pretraining) or LAMB as RVT builds it, linear
warm-up then cosine, rates absolute or per sample; the steps of a run given in epochs and the
settings its identity records."""

from __future__ import annotations

import math
import sys
from collections.abc import Collection
from dataclasses import replace

import torch

from mvpdata.configs.train import TrainConfig, rvt_steps
from mvpdata.train.dist import world
from mvpdata.train.flops import resolve_precision


def lr_at(step: int, cfg: TrainConfig, processes: int = 1) -> float:
    """Learning rate for step (0-based): linear warm-up over cfg.warmup steps (step s < warmup
    takes lr (s + 1) / warmup), then cosine from lr to min_lr over the steps after the warm-up, or
    (cosine_span "total", RVT's GradualWarmupScheduler + CosineAnnealingLR(T_max = steps)) over
    as many steps as the whole run, so that it stops short of min_lr. Per-sample rates are
    multiplied by the batch size times the number of processes (RVT: lr x bs x GPUs)."""
    k = cfg.batch_size * processes if cfg.lr_scale == "per_sample" else 1
    lr, min_lr = cfg.lr * k, cfg.min_lr * k
    if step < cfg.warmup:
        return lr * (step + 1) / cfg.warmup
    span = max(1, cfg.steps if cfg.cosine_span == "total" else cfg.steps - cfg.warmup)
    t = min(1.0, (step - cfg.warmup) / span)
    return min_lr + 0.5 * (lr - min_lr) * (1.0 + math.cos(math.pi * t))


class Lamb(torch.optim.Optimizer):
    """LAMB as RVT uses it (PerAct's copy of cybertronai/pytorch-lamb, adam=False): Adam's moments
    without bias correction, the step m / (sqrt(v) + eps) plus weight_decay * w, scaled by the
    trust ratio ||w|| (clamped to [0, 10]) / ||step|| (1 where either norm is 0)."""

    def __init__(self, params, lr: float = 1e-3, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-6,
                 weight_decay: float = 0.0):
        if lr < 0 or eps < 0 or weight_decay < 0 or not (0 <= betas[0] < 1 and 0 <= betas[1] < 1):
            raise ValueError(f"invalid LAMB settings lr={lr} betas={betas} eps={eps} weight_decay={weight_decay}")
        super().__init__(params, dict(lr=lr, betas=betas, eps=eps, weight_decay=weight_decay))

    @torch.no_grad()
    def step(self, closure=None):
        loss = None if closure is None else closure()
        for group in self.param_groups:
            b1, b2 = group["betas"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                g = p.grad
                state = self.state[p]
                if not state:
                    state["step"] = torch.zeros((), dtype=torch.float32)
                    state["exp_avg"] = torch.zeros_like(p)
                    state["exp_avg_sq"] = torch.zeros_like(p)
                state["step"] += 1
                m, v = state["exp_avg"], state["exp_avg_sq"]
                m.mul_(b1).add_(g, alpha=1 - b1)
                v.mul_(b2).addcmul_(g, g, value=1 - b2)
                upd = m / v.sqrt().add(group["eps"])
                if group["weight_decay"]:
                    upd.add_(p, alpha=group["weight_decay"])
                w_norm = p.norm().clamp(0, 10)
                u_norm = upd.norm()
                trust = torch.where((w_norm > 0) & (u_norm > 0), w_norm / u_norm, torch.ones_like(w_norm))
                p.add_(upd * trust, alpha=-group["lr"])
        return loss


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig, pretrained: Collection[str] = ()) -> torch.optim.Optimizer:
    """AdamW with weight decay on weights of two or more dimensions (not on biases, norms, embeddings'
    one-dimensional tokens), or LAMB as RVT builds it (betas (0.9, 0.999), eps 1e-6, weight decay
    on every parameter: RVT's lambda_weight_l2).

    pretrained: names (model.named_parameters()) of the parameters whose groups carry
    lr_scale = cfg.pretrained_lr_scale, which fit() multiplies into every step's rate."""
    named = [(n, p) for n, p in model.named_parameters() if p.requires_grad]
    pretrained = set(pretrained)
    unknown = pretrained - {n for n, _ in named}
    if unknown:
        raise ValueError(f"pretrained parameters the model lacks: {sorted(unknown)[:5]}")
    split = bool(pretrained) and cfg.pretrained_lr_scale != 1.0

    def groups(params: list[tuple[str, torch.nn.Parameter]], **extra) -> list[dict]:
        if not split:
            return [{"params": [p for _, p in params], **extra}]
        new = [p for n, p in params if n not in pretrained]
        old = [p for n, p in params if n in pretrained]
        return [g for g in ({"params": new, **extra}, {"params": old, "lr_scale": cfg.pretrained_lr_scale, **extra})
                if g["params"]]

    if cfg.optimizer == "lamb":
        return Lamb(groups(named), lr=cfg.lr, betas=(cfg.beta1, cfg.beta2), weight_decay=cfg.weight_decay)
    decay = [(n, p) for n, p in named if p.dim() >= 2]
    rest = [(n, p) for n, p in named if p.dim() < 2]
    return torch.optim.AdamW(groups(decay, weight_decay=cfg.weight_decay) + groups(rest, weight_decay=0.0),
                             lr=cfg.lr, betas=(cfg.beta1, cfg.beta2))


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


def resolve_train(cfg: TrainConfig, epochs: float | None, n_samples: int, device, *, say: bool = True) -> TrainConfig:
    """cfg as the run trains and its identity records it: --precision auto measured on device
    (and said on stderr when say), steps from epochs when given (with_epochs), else, where steps
    is None (train policy's default), RVT's schedule at the run's global batch (rvt_steps)."""
    precision = resolve_precision(cfg.precision, device)
    if cfg.precision == "auto" and say:
        print(f"--precision auto: {precision} (the faster matmul on {device} here)", file=sys.stderr)
    cfg = with_epochs(replace(cfg, precision=precision), epochs, n_samples)
    if cfg.steps is None:
        cfg = replace(cfg, steps=rvt_steps(cfg.batch_size, world()[1]))
    return cfg
