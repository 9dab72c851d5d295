"""The training loop shared by every training: optimiser, schedule, data order, checkpoints, logs.
Its parts live beside it, one job a file, as MAE's code splits them (TrainConfig in
mvpdata.configs.stages): optim.py (AdamW, LAMB, the schedule), dist.py (torchrun's processes), flops.py (MFU, precision);
this file is the loop itself (fit), its data order and its logs.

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
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Collection, Iterator

import numpy as np
import torch

from mvpdata.configs.train import TrainConfig
from mvpdata.core.checkpoint import safe_load, save_checkpoint
from mvpdata.core.files import atomic_write, open_append, write_figure
from mvpdata.core.outputs import mark_kept
from mvpdata.core.seeds import seed_for
from mvpdata.train.dist import barrier, init_distributed, world
from mvpdata.train.flops import recent_peak
from mvpdata.train.optim import lr_at, make_optimizer

CKPT_NAME = "ckpt.pt"
LOG_NAME = "log.jsonl"
CURVE_NAME = "curve.png"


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
    write_figure(fig, path)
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


def _start(model: torch.nn.Module, cfg: TrainConfig, out: Path, device, pretrained: Collection[str]):
    """(device, rank, processes, the network a step runs, its optimiser): torchrun's process group
    joined where there is one, the model on the device (wrapped for data-parallel steps), the
    run folder made."""
    device = init_distributed(device)
    rank, nproc = world()
    out.mkdir(parents=True, exist_ok=True)
    model.to(device)
    net = model
    if nproc > 1:
        from torch.nn.parallel import DistributedDataParallel

        net = DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)
    return device, rank, nproc, net, make_optimizer(model, cfg, pretrained)


def _resume(model: torch.nn.Module, opt, ckpt_path: Path, cfg: TrainConfig, nproc: int, device) -> int:
    """The step a run starts at: its checkpoint's (the model's, the optimiser's and the RNGs' state
    restored), else 0 with torch's RNG seeded from cfg.seed (the initialisation's draws)."""
    if not ckpt_path.is_file():
        torch.manual_seed(seed_for("init-rng", cfg.seed))
        return 0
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
    _set_rng_state(ck["rng"])
    return int(ck["step"])


def _optimiser_step(net, model: torch.nn.Module, opt, batch, loss_fn, step: int, first: int, cfg: TrainConfig,
                    nproc: int, device: torch.device) -> tuple[float, dict | None, float]:
    """One step: the learning rate set, the loss (under bf16 autocast where cfg says so), its
    gradient clipped and applied. Returns (loss, its named terms or None, learning rate)."""
    lr = lr_at(step, cfg, nproc)
    for g in opt.param_groups:
        g["lr"] = lr * g.get("lr_scale", 1.0)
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
    return loss.item(), parts, lr


def _log_row(step: int, lr: float, losses: list[float], terms: list[dict], seconds: float, cfg: TrainConfig,
             nproc: int, flops_per_sample: float | None, peak: float | None) -> dict:
    """A log row of the steps since the last: the mean loss and named terms (over the processes
    too: the global batch's), the learning rate, samples a second and, given a peak FLOP/s,
    model FLOPs utilisation."""
    names = sorted(terms[0]) if terms else []
    means = [float(np.mean(losses))] + [float(np.mean([t[k] for t in terms])) for k in names]
    if nproc > 1:  # the global batch's losses: the mean of the processes' means
        import torch.distributed as dist

        t = torch.tensor(means, dtype=torch.float64)
        dist.all_reduce(t)
        means = [float(x) / nproc for x in t]
    row = {"step": step, "loss": means[0], "lr": lr,
           "samples_per_s": len(losses) * cfg.batch_size * nproc / max(seconds, 1e-9)}
    if names:
        row["terms"] = dict(zip(names, means[1:]))
    if peak:
        row["mfu"] = flops_per_sample * row["samples_per_s"] / nproc / peak
    return row


def _loader(dataset, train_indices: np.ndarray, cfg: TrainConfig, step: int, stop: int, part: tuple[int, int],
            workers: int, collate) -> torch.utils.data.DataLoader:
    """The batches of steps [step, stop) of this process's part (StepBatches), workers loading."""
    sampler = StepBatches(train_indices, cfg.batch_size, cfg.seed, step, stop, part=part)
    return torch.utils.data.DataLoader(dataset, batch_sampler=sampler, num_workers=workers, collate_fn=collate,
                                       # its own generator: the loader's seed draw must not move torch's RNG
                                       generator=torch.Generator().manual_seed(seed_for("loader", cfg.seed, step)),
                                       prefetch_factor=4 if workers else None)


def _validate(evaluate: Callable[[torch.nn.Module], float], model: torch.nn.Module, step: int, log) -> float:
    """The validation loss at step, logged (model back in training mode); a diverged one raises."""
    val = evaluate(model)
    model.train()
    if not math.isfinite(val):  # the weights diverged in the last steps
        raise FloatingPointError(f"validation loss is {val} at step {step}; lower --lr or check the data")
    log.write(json.dumps({"step": step, "val_loss": val}) + "\n")
    log.flush()
    return val


def _result(out: Path, step: int, resumed_from: int, cfg: TrainConfig, nproc: int, wait: float, busy: float,
            peak: float | None, flops_per_sample: float | None, last_val: float | None) -> FitResult:
    rows = read_log(out)
    losses = [r["loss"] for r in rows if "loss" in r]
    done = step - resumed_from
    rate = done * cfg.batch_size * nproc / (wait + busy) if done else None
    return FitResult(step=step, resumed_from=resumed_from, peak_flops=peak,
                     mfu=flops_per_sample * rate / nproc / peak if (peak and rate) else None,
                     train_samples_per_s=rate,
                     data_wait_fraction=wait / (wait + busy) if done else None,
                     last_loss=losses[-1] if losses else None, last_val_loss=last_val)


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
    highest of its measurements at the start and at the checkpoints (recent_peak: at most one a
    minute).

    on_step(model, step), if given, is called after every optimiser step, before that step's
    checkpoint (so what it writes at a checkpointed step is never redone differently).
    loss_fn(model, batch, step) -> scalar loss for one collated batch (moved to the device by
    loss_fn itself), or (loss, {name: float}): named terms, which each log row also holds as
    their means over its steps ("terms"); evaluate(model) -> validation loss, called every
    cfg.eval_every steps and at the end. pretrained: parameter names that learn at
    cfg.pretrained_lr_scale times the rate (make_optimizer). stop_after: return after that many steps of this call (tests use it to simulate a kill)."""
    from tqdm import tqdm

    device, rank, nproc, net, opt = _start(model, cfg, out, device, pretrained)
    main = rank == 0
    ckpt_path = out / CKPT_NAME
    step = resumed_from = _resume(model, opt, ckpt_path, cfg, nproc, device)
    barrier()  # every rank has read the checkpoint before rank 0 may write the next one
    if main:
        rows = [r for r in read_log(out) if r["step"] <= step]  # what came after the checkpoint is redone
        atomic_write(out / LOG_NAME, "".join(json.dumps(r) + "\n" for r in rows))

    def checkpoint(s: int) -> None:
        if main:
            save_checkpoint(ckpt_path, {"model": model.state_dict(), "optimizer": opt.state_dict(), "step": s,
                                        "rng": _rng_state(), "train_config": cfg.to_dict(), "processes": nproc})
            mark_kept(out)  # a resume after a kill counts the time up to here (the manifest's earlier_seconds)

    stop = cfg.steps if stop_after is None else min(cfg.steps, step + stop_after)
    loader = _loader(dataset, train_indices, cfg, step, stop, (rank, nproc), workers, collate)
    peak = recent_peak(cfg.precision, device) if flops_per_sample else None
    log = open_append(out / LOG_NAME) if main else open(os.devnull, "w")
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
            loss, parts, lr = _optimiser_step(net, model, opt, batch, loss_fn, step, rank * cfg.batch_size, cfg, nproc,
                                             device)
            window_loss.append(loss)
            if parts:
                window_terms.append(parts)
            t2 = time.perf_counter()
            wait += t1 - t0
            busy += t2 - t1
            step += 1
            bar.update(1)
            if step % cfg.log_every == 0 or step == cfg.steps:
                now = time.perf_counter()
                row = _log_row(step, lr, window_loss, window_terms, now - t_mark, cfg, nproc,
                               flops_per_sample, peak)
                log.write(json.dumps(row) + "\n")
                log.flush()
                bar.set_postfix(loss=f"{row['loss']:.4f}")
                window_loss, window_terms, t_mark = [], [], now
            if evaluate is not None and (step % cfg.eval_every == 0 or step == cfg.steps):
                if main:
                    last_val = _validate(evaluate, model, step, log)
                barrier()
                t_mark = time.perf_counter()
            if on_step is not None and main:
                on_step(model, step)
            if step % cfg.ckpt_every == 0 or step == cfg.steps:
                checkpoint(step)
                if peak:  # measured again: one taken while another process held the cores reads low
                    peak = max(peak, recent_peak(cfg.precision, device))
                t_mark = time.perf_counter()
        for _ in it:  # the sampler is spent: this ends the loader and stops its workers here
            pass
    finally:
        bar.close()
        log.close()
    barrier()
    if main:
        plot_curve(read_log(out), out / CURVE_NAME, title)
    return _result(out, step, resumed_from, cfg, nproc, wait, busy, peak, flops_per_sample, last_val)
