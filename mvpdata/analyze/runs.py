"""What a train policy run's log and weights say about where it went (docs/results.md).

    mvpdata analyze runs RUN_DIR ... [--last 200] [--start ENCODER|fresh]

For each RUN_DIR (a `train policy` out folder): the mean training loss and each loss term's mean
over the log rows of the last --last steps (translation, yaw, gripper, collision: the numbers
docs/results.md compares between rows), and the gripper term every 200 steps. With --start, how
far the encoder's weights moved in training, each tensor's ||W_end - W_start|| / ||W_start||:
from the pretrained encoder the run started from (ENCODER: train mae's run folder or its
encoder.pt, checked against the hash the run's manifest records) or from the fresh weights its
seed draws (`fresh`: a run from scratch). RVT's
fc_bef_attn is split into its image columns and its proprio columns (the proprio half of every
token, which pretraining never sees: it is zero there).
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path

TERMS = ("trans", "rot_z", "grip", "collide")


def term_means(rows: list[dict], last: int) -> dict:
    """The mean of loss and of every TERMS entry over the rows whose step is past the final step
    minus `last` (log rows carry their own window's means)."""
    rows = [r for r in rows if "loss" in r]
    if not rows:
        raise ValueError("no training rows in the log")
    end = max(r["step"] for r in rows)
    tail = [r for r in rows if r["step"] > end - last] or rows[-1:]
    out = {"loss": statistics.fmean(r["loss"] for r in tail)}
    for k in TERMS:
        vals = [r["terms"][k] for r in tail if k in r.get("terms", {})]
        if vals:
            out[k] = statistics.fmean(vals)
    return out


def relative_change(start: dict, end: dict, split: dict[str, int] | None = None) -> dict[str, float]:
    """{name: ||end - start|| / ||start||} over the floating tensors of `start` (state dicts of
    torch tensors; those that start at zero are left out); split {name: c} reports a 2-D weight as name[:c] and name[c:] (its columns)."""
    out = {}
    for k, a in start.items():
        if not a.is_floating_point() or k not in end:
            continue
        b = end[k].to(a.dtype)
        parts = [(k, a, b)]
        if split and k in split:
            c = split[k]
            parts = [(f"{k}[:, :{c}]", a[:, :c], b[:, :c]), (f"{k}[:, {c}:]", a[:, c:], b[:, c:])]
        for name, x, y in parts:
            n = float(x.norm())
            if n > 0:  # a tensor that starts at zero (a fresh bias) has no relative change
                out[name] = float((y - x).norm()) / n
    return out


def _start_state(run: Path, how: str, model):
    from mvpdata.core.manifest import read_manifest
    from mvpdata.policies.rvt.files import build_policy, load_encoder

    if how == "fresh":
        seed = read_manifest(run)["identity"]["train"]["seed"]
        fresh = build_policy(model.cfg, seed=seed).state_dict()
        return {k: fresh[k] for k in model.encoder_keys()}
    from mvpdata.core.manifest import file_record
    from mvpdata.policies.rvt.files import ENCODER_NAME

    path = Path(how) / ENCODER_NAME if Path(how).is_dir() else Path(how)
    want = (read_manifest(run)["identity"].get("start") or {}).get("encoder")
    if want is None:
        raise ValueError(f"{run}: started from no pretrained encoder; give --start fresh")
    if file_record(path)["sha256"] != want:
        raise ValueError(f"{path}: not the encoder {run} started from (its sha256 differs from the manifest's)")
    ident = read_manifest(run)["identity"]
    enc = load_encoder(path).state_dict()
    if ident.get("fresh_proprio"):  # fc_bef_attn's proprio columns started fresh, not from the encoder
        start = build_policy(model.cfg, enc, seed=ident["train"]["seed"]).state_dict()
        return {k: start[k] for k in enc}
    return enc


def run(args) -> None:
    """The `mvpdata analyze runs` command: args holds its options (cli/analyze.py)."""
    for run in args.runs:
        log = run / "log.jsonl"
        if not log.is_file():
            raise ValueError(f"{run}: no log.jsonl (not a train policy run folder)")
        rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
        m = term_means(rows, args.last)
        grip = " ".join(f"{r['step']}:{r['terms']['grip']:.3f}" for r in rows
                        if "terms" in r and r["step"] % 200 == 0)
        print(f"{run}: last {args.last} steps: " + ", ".join(f"{k} {v:.3f}" for k, v in m.items()))
        print(f"  gripper term by step: {grip}")
        if args.start:
            from mvpdata.policies.rvt.files import load_policy

            model, _ = load_policy(run)
            end = model.state_dict()
            start = _start_state(run, args.start, model)
            key = next(k for k in start if k.startswith("fc_bef_attn") and k.endswith("weight"))
            ch = relative_change(start, end, split={key: model.cfg.im_channels})
            print("  encoder weights moved (||W_end - W_start|| / ||W_start||): "
                  + ", ".join(f"{k} {v:.3f}" for k, v in ch.items() if k.startswith("fc_bef_attn")))
            layers = [v for k, v in ch.items() if k.startswith("layers.")]
            if layers:
                print(f"  attention layers: median {statistics.median(layers):.3f} over {len(layers)} tensors")
    return None

