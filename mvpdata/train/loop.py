"""The training loop shared by every training: optimiser, schedule, data order, checkpoints, logs.

Short and explicit, in the manner of nanoGPT's train.py: no framework. What a training supplies
is a model, a dataset and a loss function; fit() does the rest:

* AdamW (weight decay on matrices only; 3D-MVP's pretraining) or LAMB (RVT's finetuning: weight
  decay on every parameter), linear warm-up then cosine decay to min_lr, the learning rate either
  absolute or per sample (RVT's: multiplied by the batch size);
* data order fixed by the seed: epoch e visits the training indices in the order of a permutation
  drawn from (seed, e), and step s takes positions [s B, (s + 1) B) of that sequence, so a resumed
  run sees the batches it would have seen, whatever the number of loader workers;
* checkpoints (model, optimiser, step, RNG state) written atomically every ckpt_every steps and at
  the end; fit() resumes from the last one, so a killed run loses at most ckpt_every steps and
  ends with the weights an uninterrupted run gives;
* log.jsonl (step, loss, lr, samples/s, the share of time spent waiting for data; validation
  loss every eval_every steps) and curve.png;
* many processes (torchrun): DistributedDataParallel, NCCL on CUDA and gloo on CPU. batch_size
  is per process; step s's global batch is positions [s B W, (s + 1) B W) of the same sequence,
  rank r taking its r-th B of them, and loss_fn is told where its part starts, so that W
  processes of batch B compute what one process of batch B W computes. The per-sample learning
  rate is multiplied by B W (RVT's rule). Rank 0 alone writes the log, checkpoints and pictures;
  every rank resumes from the same checkpoint, under any number of processes.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable, Collection, Iterator

import numpy as np
import torch

from mvpdata.checkpoint import read_model_file, safe_load, save_checkpoint
from mvpdata.runtime import check_device, seed_for

#: what other modules read from here; the checkpoint and runtime helpers live in their own rooms
__all__ = ["TrainConfig", "train_identity", "with_epochs", "world", "init_distributed", "is_main", "barrier",
           "broadcast", "on_main", "peak_flops", "pick_precision", "resolve_precision", "forward_flops", "lr_at",
           "Lamb", "make_optimizer", "StepBatches", "read_log", "plot_curve", "FitResult", "fit", "CKPT_NAME",
           "LOG_NAME", "CURVE_NAME", "check_device", "seed_for", "read_model_file", "safe_load", "save_checkpoint"]

CKPT_NAME = "ckpt.pt"
LOG_NAME = "log.jsonl"
CURVE_NAME = "curve.png"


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


def world() -> tuple[int, int]:
    """(rank, number of processes) of this training: torchrun's RANK and WORLD_SIZE, else (0, 1)."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


def init_distributed(device: str | torch.device) -> torch.device:
    """Join torchrun's process group when there is one (WORLD_SIZE > 1): NCCL for CUDA, gloo for
    CPU. Returns this process's device (cuda:LOCAL_RANK for CUDA)."""
    import torch.distributed as dist

    device = torch.device(device)
    rank, n = world()
    if n <= 1:
        return device
    if device.type == "cuda":
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return device


def is_main() -> bool:
    """Whether this process writes outputs (rank 0, or the only process)."""
    return world()[0] == 0


def barrier() -> None:
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.barrier()


def broadcast(obj):
    """obj as rank 0 has it, on every rank (itself when there is one process)."""
    import torch.distributed as dist

    if not (dist.is_available() and dist.is_initialized()):
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def on_main(fn: Callable, *args, **kwargs):
    """fn(*args, **kwargs) on rank 0 alone (what writes outputs), its result (or its exception)
    handed to every rank."""
    if world()[1] <= 1:
        return fn(*args, **kwargs)
    res = err = None
    if is_main():
        try:
            res = fn(*args, **kwargs)
        except Exception as exc:  # raised on every rank, not only here
            err = exc
    res, err = broadcast((res, err))
    if err is not None:
        raise err
    return res


def peak_flops(precision: str = "fp32", device: str | torch.device = "cpu", n: int = 2048,
               budget_s: float = 1.0) -> float:
    """FLOP/s of an n^3 matrix product in the run's dtype on this device and its threads: the
    peak a run's model FLOPs utilisation is measured against (best of 3, after a warm-up).

    The product grows from 256 towards n only while three products of the next size fit in
    budget_s seconds: where the dtype is slow (bf16 on a CPU without AVX-512 BF16 or AMX runs at
    about 1.4 GFLOP/s, one 2048^3 product taking 12 s) measuring still costs about a second."""
    device = torch.device(device)
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32

    def timed(a, b) -> float:
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        t = time.perf_counter()
        a @ b
        if device.type == "cuda":
            torch.cuda.synchronize(device)
        return time.perf_counter() - t

    g = torch.Generator().manual_seed(0)
    size = 256
    while True:  # grow while three products of the next size fit the budget (8x the work each time)
        a = torch.randn(size, size, generator=g).to(device, dtype)
        b = torch.randn(size, size, generator=g).to(device, dtype)
        timed(a, b)  # warm-up
        best = min(timed(a, b) for _ in range(3))
        if size * 2 > n or 3 * 8 * best > budget_s:
            return 2.0 * size ** 3 / best
        size *= 2


def pick_precision(device: str | torch.device = "cpu") -> str:
    """"bf16" where a bf16 matrix product runs at least 1.3x faster than fp32 on this device and
    its threads (AMX Xeons, GPUs), else "fp32" (CPUs without bf16 units, where bf16 is emulated
    and 3-40x slower): what `--precision auto` resolves to, measured in about two seconds."""
    if torch.device(device).type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if peak_flops("bf16", device) > 1.3 * peak_flops("fp32", device) else "fp32"


def resolve_precision(spec: str, device: str | torch.device = "cpu") -> str:
    """spec ("fp32", "bf16" or "auto") as the precision a run records and trains in; "auto" is
    pick_precision's measurement. Refused under torchrun, where every process must train alike
    and each would measure on its own: give fp32 or bf16 there."""
    if spec != "auto":
        return spec
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        raise ValueError("--precision auto measures in each process, which could disagree under torchrun: "
                         "give --precision fp32 or bf16")
    return pick_precision(device)


def forward_flops(fn: Callable[[], object]) -> float:
    """FLOPs that fn() spends in torch operators (torch.utils.flop_counter), run without grad."""
    from torch.utils.flop_counter import FlopCounterMode

    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        fn()
    return float(counter.get_total_flops())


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


class StepBatches(torch.utils.data.Sampler):
    """Batches of dataset indices for steps [start, stop): step s takes positions [s B, (s + 1) B) of
    the sequence formed by one permutation of `indices` per epoch, epoch e's drawn from (seed, e)."""

    def __init__(self, indices: np.ndarray, batch_size: int, seed: int, start: int, stop: int,
                 part: tuple[int, int] = (0, 1)):
        if len(indices) == 0:
            raise ValueError("no training samples")
        self.indices = np.asarray(indices)
        self.batch_size, self.seed, self.start, self.stop = batch_size, seed, start, stop
        self.rank, self.parts = part  # rank r of W takes the r-th batch_size of each step's W batch_size

    def __len__(self) -> int:
        return max(0, self.stop - self.start)

    def _epoch(self, e: int) -> np.ndarray:
        rng = np.random.default_rng(seed_for("epoch", self.seed, e))
        return self.indices[rng.permutation(len(self.indices))]

    def __iter__(self) -> Iterator[list[int]]:
        n, b = len(self.indices), self.batch_size
        g = b * self.parts
        cache: dict[int, np.ndarray] = {}
        for s in range(self.start, self.stop):
            batch = []
            for pos in range(s * g + self.rank * b, s * g + (self.rank + 1) * b):
                e = pos // n
                if e not in cache:
                    cache.clear()
                    cache[e] = self._epoch(e)
                batch.append(int(cache[e][pos % n]))
            yield batch


def _rng_state() -> dict:
    state = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def read_log(out: Path) -> list[dict]:
    path = out / LOG_NAME
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def plot_curve(rows: list[dict], path: Path, title: str = "") -> Path:
    """Training loss (and validation loss where logged) against step, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    terms = sorted({k for r in rows for k in r.get("terms", {})})
    fig, axes = plt.subplots(1, 2 if terms else 1, figsize=(11 if terms else 6, 3.6), dpi=100, squeeze=False)
    ax = axes[0, 0]
    tr = [(r["step"], r["loss"]) for r in rows if "loss" in r]
    va = [(r["step"], r["val_loss"]) for r in rows if "val_loss" in r]
    if tr:
        ax.plot(*zip(*tr), label="train", lw=1)
    if va:
        ax.plot(*zip(*va), "o-", label="validation", ms=3)
    if terms:  # each term of the training loss, to see one head stall while the sum falls
        tx = axes[0, 1]
        for k in terms:
            pts = [(r["step"], max(r["terms"][k], 1e-6)) for r in rows if k in r.get("terms", {})]
            tx.plot(*zip(*pts), label=k, lw=1)
        tx.set_xlabel("step")
        tx.set_ylabel("training loss term")
        tx.set_yscale("log")
        tx.grid(alpha=0.3)
        tx.legend(fontsize=7)
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


@dataclass
class FitResult:
    step: int
    resumed_from: int
    train_samples_per_s: float | None
    data_wait_fraction: float | None
    last_loss: float | None
    last_val_loss: float | None
    peak_flops: float | None = None
    mfu: float | None = None


def fit(model: torch.nn.Module, dataset, train_indices: np.ndarray, loss_fn: Callable[[torch.nn.Module, dict, int], torch.Tensor],
        cfg: TrainConfig, out: Path, *, evaluate: Callable[[torch.nn.Module], float] | None = None, workers: int = 0,
        device: str | torch.device = "cpu", collate=None, progress: bool = True, title: str = "",
        stop_after: int | None = None, on_step: Callable[[torch.nn.Module, int], None] | None = None,
        flops_per_sample: float | None = None, pretrained: Collection[str] = ()) -> FitResult:
    """Train model on dataset[train_indices] for cfg.steps steps, resuming from out/ckpt.pt if present.

    Under torchrun each process runs fit() on its part of every step's batch (module docstring);
    loss_fn(model, batch, step, first) then gets `first`, the position of its batch's first sample
    within the step's global batch (0 for one process), to draw per-sample randomness from.
    flops_per_sample (a training step's model FLOPs per sample: about 3 x the forward's), if
    given, puts model FLOPs utilisation in the log: flops_per_sample x samples/s over the FLOP/s
    of a matmul in the run's dtype on the same device and threads (peak_flops), per process: the
    highest of its measurements at the start and at every checkpoint.

    on_step(model, step), if given, is called after every optimiser step, before that step's
    checkpoint (so what it writes at a checkpointed step is never redone differently).
    loss_fn(model, batch, step) -> scalar loss for one collated batch (moved to the device by
    loss_fn itself), or (loss, {name: float}): named terms, which each log row also holds as
    their means over its steps ("terms"); evaluate(model) -> validation loss, called every
    cfg.eval_every steps and at the end. pretrained: parameter names that learn at
    cfg.pretrained_lr_scale times the rate (make_optimizer). stop_after: return after that many steps of this call (tests use it to simulate a kill)."""
    from tqdm import tqdm

    device = init_distributed(device)
    rank, nproc = world()
    main = rank == 0
    out.mkdir(parents=True, exist_ok=True)
    model.to(device)
    net = model
    if nproc > 1:
        from torch.nn.parallel import DistributedDataParallel

        net = DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)
    opt = make_optimizer(model, cfg, pretrained)
    step = 0
    ckpt_path = out / CKPT_NAME
    if ckpt_path.is_file():
        ck = safe_load(ckpt_path, map_location=device)
        # step s's global batch is positions [s G, (s + 1) G) of the data sequence (G = B x W): a
        # resume under another G would skip or repeat samples and change the per-sample rate
        prev_w = int(ck.get("processes", 1))
        prev_b = int((ck.get("train_config") or {}).get("batch_size", cfg.batch_size))
        if prev_w * prev_b != nproc * cfg.batch_size:
            g = prev_w * prev_b
            raise ValueError(f"{ckpt_path}: trained with a global batch of {g} ({prev_w} process(es) x --batch-size "
                             f"{prev_b}); resuming as {nproc} x {cfg.batch_size} = {nproc * cfg.batch_size} would "
                             "change the training (the samples each step sees, the per-sample learning rate). "
                             f"Resume with processes x --batch-size = {g}, or start again with --overwrite")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        step = int(ck["step"])
        _set_rng_state(ck["rng"])
    else:
        torch.manual_seed(seed_for("init-rng", cfg.seed))
    resumed_from = step
    barrier()  # every rank has read the checkpoint before rank 0 may write the next one
    if main:
        rows = [r for r in read_log(out) if r["step"] <= step]  # what came after the checkpoint is redone
        (out / LOG_NAME).write_text("".join(json.dumps(r) + "\n" for r in rows))

    def checkpoint(s: int) -> None:
        if main:
            save_checkpoint(ckpt_path, {"model": model.state_dict(), "optimizer": opt.state_dict(), "step": s,
                                        "rng": _rng_state(), "train_config": cfg.to_dict(), "processes": nproc})

    stop = cfg.steps if stop_after is None else min(cfg.steps, step + stop_after)
    sampler = StepBatches(train_indices, cfg.batch_size, cfg.seed, step, stop, part=(rank, nproc))
    loader = torch.utils.data.DataLoader(dataset, batch_sampler=sampler,
                                         num_workers=workers, collate_fn=collate,
                                         # its own generator: the loader's seed draw must not move torch's RNG
                                         generator=torch.Generator().manual_seed(seed_for("loader", cfg.seed, step)),
                                         prefetch_factor=4 if workers else None)
    peak = peak_flops(cfg.precision, device) if flops_per_sample else None
    log = open(out / LOG_NAME, "a") if main else open(os.devnull, "w")
    bar = tqdm(total=cfg.steps, initial=step, desc="train", unit="step", disable=not progress or not main,
               dynamic_ncols=True)
    wait = busy = 0.0
    window_loss: list[float] = []
    window_terms: list[dict] = []
    last_val = None
    t_mark = time.perf_counter()
    model.train()
    try:
        it = iter(loader)
        while step < stop:
            t0 = time.perf_counter()
            batch = next(it)
            t1 = time.perf_counter()
            lr = lr_at(step, cfg, nproc)
            for g in opt.param_groups:
                g["lr"] = lr * g.get("lr_scale", 1.0)
            first = rank * cfg.batch_size
            if cfg.precision == "bf16":
                with torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16):
                    loss = loss_fn(net, batch, step, first)
            else:
                loss = loss_fn(net, batch, step, first)
            loss, parts = loss if isinstance(loss, tuple) else (loss, None)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"loss is {loss.item()} at step {step}; lower --lr or check the data")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            window_loss.append(loss.item())
            if parts:
                window_terms.append(parts)
            t2 = time.perf_counter()
            wait += t1 - t0
            busy += t2 - t1
            step += 1
            bar.update(1)
            if step % cfg.log_every == 0 or step == cfg.steps:
                now = time.perf_counter()
                names = sorted(window_terms[0]) if window_terms else []
                means = [float(np.mean(window_loss))] + [float(np.mean([t[k] for t in window_terms])) for k in names]
                if nproc > 1:  # the global batch's losses: the mean of the processes' means
                    import torch.distributed as dist

                    t = torch.tensor(means, dtype=torch.float64)
                    dist.all_reduce(t)
                    means = [float(x) / nproc for x in t]
                row = {"step": step, "loss": means[0], "lr": lr,
                       "samples_per_s": len(window_loss) * cfg.batch_size * nproc / max(now - t_mark, 1e-9)}
                if names:
                    row["terms"] = dict(zip(names, means[1:]))
                if peak:
                    row["mfu"] = flops_per_sample * row["samples_per_s"] / nproc / peak
                log.write(json.dumps(row) + "\n")
                log.flush()
                bar.set_postfix(loss=f"{row['loss']:.4f}")
                window_loss, window_terms, t_mark = [], [], now
            if evaluate is not None and (step % cfg.eval_every == 0 or step == cfg.steps):
                if main:
                    last_val = evaluate(model)
                    model.train()
                    log.write(json.dumps({"step": step, "val_loss": last_val}) + "\n")
                    log.flush()
                barrier()
                t_mark = time.perf_counter()
            if on_step is not None and main:
                on_step(model, step)
            if step % cfg.ckpt_every == 0 or step == cfg.steps:
                checkpoint(step)
                if peak:  # measured again: one taken while another process held the cores reads low
                    peak = max(peak, peak_flops(cfg.precision, device))
                t_mark = time.perf_counter()
        for _ in it:  # the sampler is spent: this ends the loader and stops its workers here
            pass
    finally:
        bar.close()
        log.close()
    barrier()
    rows = read_log(out)
    if main:
        plot_curve(rows, out / CURVE_NAME, title)
    losses = [r["loss"] for r in rows if "loss" in r]
    done = step - resumed_from
    rate = done * cfg.batch_size * nproc / (wait + busy) if done else None
    return FitResult(step=step, resumed_from=resumed_from, peak_flops=peak,
                     mfu=flops_per_sample * rate / nproc / peak if (peak and rate) else None,
                     train_samples_per_s=rate,
                     data_wait_fraction=wait / (wait + busy) if done else None,
                     last_loss=losses[-1] if losses else None, last_val_loss=last_val)
