"""`train policy`: RVT's network (mvpdata.models.rvt), optionally starting from train mae's
encoder (3D-MVP) or from an RVT checkpoint, trained on a demos store as RVT trains it, with its
virtual views rendered on the fly.

A sample is a camera frame of a successful demonstration paired with the next keyframe's action
(mvpdata.store.demos). Its four cameras are fused into one cloud inside the scene bounds, moved
with the action by RVT's SE(3) augmentation (drawn from (seed, step, position in the batch)), and
rendered into the five virtual views as RVT renders them (channels 0-2 the composited cube
xyz); during training RVT's image noise is added (uniform, up to img_aug times a uniform draw, on
channels 0-6, then clamped to [-1, 1]). The instruction becomes (77, 512) token embeddings
(mvpdata.models.language). Loss: RVT's sum of the heatmaps' cross-entropy against its Gaussian
targets (averaged over views and samples), the three rotation axes' cross-entropies, gripper open
and ignore collisions (mvpdata.ops.actions has the targets). Optimiser and schedule: RVT_RECIPE.

Out, in the run folder: policy.pt (what eval loads), ckpt.pt, log.jsonl, curve.png,
heatmaps.png (a training sample's predicted heatmaps with the target marked) and manifest.json.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from mvpdata import contract
from mvpdata.configs.train import POLICY_TRAIN, PolicyParams, TrainConfig
from mvpdata.core import location as loc
from mvpdata.core.errors import StageError
from mvpdata.core.manifest import file_record, new_manifest, read_manifest
from mvpdata.core.outputs import check_input, finish_output, prepare_output
from mvpdata.core.runtime import check_device
from mvpdata.models.rvt import RVTMVT
from mvpdata.ops import actions
from mvpdata.policies.rvt.files import POLICY_NAME, build_policy, save_policy
from mvpdata.policies.rvt.heads import policy_loss, targets
from mvpdata.policies.rvt.inputs import collate, instruction_embedder, prepare_batch
from mvpdata.train.dist import init_distributed, on_main
from mvpdata.train.loop import fit
from mvpdata.train.optim import resolve_train, train_identity

HEATMAPS_NAME = "heatmaps.png"

def _starting_weights(params: PolicyParams, encoder, init_rvt):
    """(network config, encoder E's state or None, an RVT checkpoint's whole state or None, what
    the run starts from as its identity names it: None from scratch, else the file's sha256)."""
    from mvpdata.policies.rvt.files import ENCODER_NAME, load_encoder
    from mvpdata.policies.rvt.rvt_io import read_rvt_checkpoint

    enc_state = init_state = None
    start = None
    if encoder is not None:
        enc = load_encoder(encoder)
        cfg = enc.cfg
        if cfg.img_size != params.image_size:
            raise StageError(f"{encoder}: the encoder takes {cfg.img_size} px views, not {params.image_size}")
        if params.patch_size not in (None, cfg.img_patch_size):
            raise StageError(f"{encoder}: the encoder's patch is {cfg.img_patch_size} px, not {params.patch_size}")
        enc_state = enc.state_dict()
        start = {"encoder": file_record(Path(encoder) if Path(encoder).is_file() else Path(encoder) / ENCODER_NAME)["sha256"]}
    elif init_rvt is not None:
        init_state, cfg = read_rvt_checkpoint(init_rvt)
        if cfg.img_size != params.image_size:
            raise StageError(f"{init_rvt}: the network takes {cfg.img_size} px views, not {params.image_size}")
        start = {"init_rvt": file_record(Path(init_rvt))["sha256"]}
    else:
        try:
            cfg = params.network()
        except ValueError as exc:
            raise StageError(str(exc)) from None
    return cfg, enc_state, init_state, start


def _text_files(params: PolicyParams) -> dict:
    """{"clip_weights", "clip_vocab": {path, sha256}} of a CLIP text encoder's files; {} for the others."""
    if params.text != "clip":
        return {}
    vocab = params.clip_vocab or str(Path(params.clip_weights).with_name("bpe_simple_vocab_16e6.txt.gz"))
    return {"clip_weights": {"path": str(Path(params.clip_weights).resolve()),
                              "sha256": file_record(Path(params.clip_weights))["sha256"]},
            "clip_vocab": {"path": str(Path(vocab).resolve()), "sha256": file_record(Path(vocab))["sha256"]}}


def policy_identity(params: PolicyParams, cfg, start: dict | None, fresh_proprio: bool, text_files: dict,
                    train: TrainConfig, demos_id, snapshots, outputs) -> dict:
    """What a policy run's weights depend on (its output's identity): the network, its start,
    the augmentation, the text encoder's files, the schedule, the demonstrations and their
    content hashes. A setting at its old value is left out, so earlier runs keep their identity."""
    return {"network": cfg.to_dict(), "arch": params.arch if start is None else None, "start": start,
            "augment": params.augment, "img_aug": params.img_aug, "text": params.text,
            **({} if (params.aug_translation, params.aug_yaw) == (0.125, 45.0) else
               {"aug_translation": params.aug_translation if isinstance(params.aug_translation, (int, float))
                else [float(v) for v in params.aug_translation], "aug_yaw": params.aug_yaw}),
            **({} if params.time_input else {"time_input": False}),
            # absent for runs that loaded every encoder weight, as all did before the option
            **({"fresh_proprio": True} if fresh_proprio else {}),
            "text_files": {k: v["sha256"] for k, v in text_files.items()},
            "image_size": params.image_size, "train": train_identity(train), "demos": demos_id,
            "snapshots": sorted(snapshots),
            "demos_hashes": hashlib.sha256(json.dumps(outputs, sort_keys=True).encode()).hexdigest()}


def train_policy(demos, out: str | Path, *, params: PolicyParams = PolicyParams(),
                 encoder: str | Path | None = None, init_rvt: str | Path | None = None,
                 train: TrainConfig = TrainConfig(**POLICY_TRAIN), epochs: float | None = None, workers: int = 2,
                 device: str = "cpu", overwrite: bool = False, progress: bool = True,
                 stop_after: int | None = None, snapshots: tuple[int, ...] = (),
                 pretrained_proprio: bool = False) -> dict | None:
    """Train (or resume, or find finished) a policy run; returns its manifest, None if stopped early.

    The network: params.arch at params.image_size from scratch; or its encoder E from `encoder`
    (train mae's encoder.pt: the 3D-MVP finetuning); or every weight from `init_rvt` (an RVT
    checkpoint, e.g. one of RVT's released models). train: by default the command's (POLICY_TRAIN:
    RVT's recipe and schedule). snapshots: steps at which a policy file is also kept
    (`policy-<step>.pt`, loadable by eval like policy.pt), for learning curves. With `encoder`, fc_bef_attn's proprio-half columns start fresh unless
    pretrained_proprio (build_policy)."""
    from mvpdata.store.demos import open_demos

    if encoder is not None and init_rvt is not None:
        raise StageError("give --encoder or --init-rvt, not both")
    if pretrained_proprio and encoder is None:
        raise StageError("--pretrained-proprio applies to a pretrained encoder: give --encoder")
    from mvpdata.store.common import expand_stores

    paths, out = expand_stores(demos, "demos store"), Path(out)
    demos = paths[0]
    check_device(device)
    device = init_distributed(device)  # under torchrun: this rank's device
    if params.clip_weights and params.text != "clip":  # --clip-weights implies --text clip
        params = replace(params, text="clip")
    instruction_embedder(params)  # an unknown name or a missing CLIP file fails before any work
    for p in paths:
        check_input(p, "demos store")
    text_files = _text_files(params)
    ds = open_demos(paths)
    if len(ds) == 0:
        raise StageError(f"{demos}: no samples (no successful episode with a keyframe after a camera frame)")
    train = resolve_train(train, epochs, len(ds), device, say=progress)
    cfg, enc_state, init_state, start = _starting_weights(params, encoder, init_rvt)
    if train.pretrained_lr_scale != 1.0 and start is None:
        raise StageError("--encoder-lr-scale applies to pretrained weights: give --encoder or --init-rvt")
    width = instruction_embedder(params)(["a"]).shape[-1]
    if width != cfg.lang_dim:
        raise StageError(f"the {params.text} text encoder gives {width}-wide embeddings; the network takes {cfg.lang_dim}")
    src_mans = [read_manifest(p, items=False) for p in paths]  # their header and outputs
    outputs = src_mans[0]["outputs"] if len(paths) == 1 else [m["outputs"] for m in src_mans]
    demos_id = loc.identity(demos) if len(paths) == 1 else [loc.identity(p) for p in paths]
    bad = [s for s in snapshots if not 0 < s < train.steps]
    if bad:
        raise StageError(f"--snapshots {bad}: must lie between 0 and the {train.steps} steps (the last is policy.pt)")
    identity = policy_identity(params, cfg, start, encoder is not None and not pretrained_proprio, text_files, train,
                               demos_id, snapshots, outputs)
    inputs = list(paths) + [Path(p) for p in (encoder, init_rvt, params.clip_weights, params.clip_vocab) if p]
    done = on_main(prepare_output, out, identity, overwrite=overwrite, inputs=inputs, stage="train-policy",
                   create=lambda: out.mkdir(parents=True))
    if done is not None:
        return done
    model = build_policy(cfg, enc_state, init_state=init_state, seed=train.seed,
                         pretrained_proprio=pretrained_proprio)
    # the encoder E's parameters, the part a pretrained start brings (an RVT checkpoint brings all,
    # but its encoder is what 3D-MVP compares)
    pretrained = () if start is None else sorted(set(model.encoder_keys()) & {n for n, _ in model.named_parameters()})
    terms: list[dict] = []

    def loss_fn(m, batch, step, first=0):
        img, prop, lang, act = prepare_batch(batch, step, train.seed, params, device, first=first)
        loss, parts = policy_loss(m(img, prop, lang), {k: v.to(device) for k, v in targets(act, params.image_size).items()})
        terms.append(parts)
        return loss, parts

    tasks = sorted({e["task"] for e in ds.episodes if e.get("success")})

    def info_at(step: int) -> dict:
        return {"demos": demos_id, "tasks": tasks, "image_size": params.image_size, "start": start,
                "text": params.text, "text_files": text_files, "camera_size": int(ds.attrs.get("image_size", 128)),
                "time_input": params.time_input, "steps": step, "seed": train.seed}

    def on_step(m, step: int) -> None:
        if step in snapshots:
            save_policy(out / snapshot_name(step), m, info_at(step))

    begun = "from scratch" if start is None else (f"encoder {Path(encoder).name}" if encoder else f"RVT {Path(init_rvt).name}")
    from mvpdata.models.rvt import model_flops

    res = fit(model, ds, np.arange(len(ds)), loss_fn, train, out, workers=workers, device=device, collate=collate,
              flops_per_sample=3 * model_flops(cfg),
              progress=progress, stop_after=stop_after, title=f"train policy: {loc.name(demos)}, {begun}", on_step=on_step,
              pretrained=pretrained)
    if res.step < train.steps:
        return None
    return on_main(_finish, model, ds, out, params, info_at(res.step), identity, workers, device, demos_id, paths,
                   src_mans, terms, res, tasks, snapshots)


def _finish(model, ds, out, params, info, identity, workers, device, demos_id, paths, src_mans, terms, res, tasks,
            snapshots) -> dict:
    """What rank 0 writes at the end of train policy: policy.pt, the heatmaps, the manifest."""
    from mvpdata.models.rvt import model_flops
    from mvpdata.train.dist import world

    save_policy(out / POLICY_NAME, model, info)
    save_heatmaps(model, ds, out / HEATMAPS_NAME, params, device)
    man = new_manifest("train-policy", {**identity, "workers": workers, "device": str(device)}, seed=info["seed"],
                       source={"kind": "demos", "path": demos_id})
    man["identity"] = identity
    man["inputs"] = [{"path": str(loc.join(p, contract.MANIFEST_NAME)), "outputs": m["outputs"]} for p, m in zip(paths, src_mans)]
    last = terms[-1] if terms else {}
    man["summary"] = {"steps": res.step, "samples": len(ds), "tasks": tasks, "processes": world()[1],
                      "final_loss": res.last_loss,
                      "final_terms": last, "parameters": sum(p.numel() for p in model.parameters()),
                      "train_samples_per_s": res.train_samples_per_s, "data_wait_fraction": res.data_wait_fraction,
                      "model_flops_per_sample": 3 * model_flops(model.cfg),
                      "peak_flops": res.peak_flops, "mfu": res.mfu, "resumed_from": res.resumed_from}
    man["outputs"] = {POLICY_NAME: file_record(out / POLICY_NAME)}
    for s in sorted(snapshots):
        man["outputs"][snapshot_name(s)] = file_record(out / snapshot_name(s))
    return finish_output(out, man)


def snapshot_name(step: int) -> str:
    """The policy file kept at a snapshot step (train policy --snapshots)."""
    return f"policy-{step}.pt"


def save_heatmaps(model: RVTMVT, ds, path: Path, params: PolicyParams, device="cpu") -> Path:
    """PNG of sample 0: per view, the rendered RGB with the target pixel marked, and the predicted heatmap."""
    from mvpdata.core.files import write_image
    from mvpdata.ops.pictures import rows_grid

    s = params.image_size
    batch = collate([ds[0]])
    img, prop, lang, act = prepare_batch(batch, 0, 0, params, device, training=False)
    model.eval()
    with torch.no_grad():
        heat = torch.softmax(model(img, prop, lang)["trans"][0].flatten(1).float(), -1).view(-1, s, s).cpu()
    rgb = (img[0, :, contract.CH_RGB].clamp(0, 1).permute(0, 2, 3, 1).cpu().numpy() * 255).astype(np.uint8)
    pix = np.rint(actions.project(act[0, :3].numpy()[None], image_size=s)[0]).astype(int)
    for v, (c, r) in enumerate(pix):
        r0, r1, c0, c1 = max(r - 2, 0), min(r + 3, s), max(c - 2, 0), min(c + 3, s)
        rgb[v, r0:r1, c0:c1] = (255, 255, 0)
    h = (heat / heat.amax(dim=(1, 2), keepdim=True).clamp_min(1e-12)).numpy()
    hm = np.stack([255 * h, 80 * h, 255 * (1 - h)], axis=-1).astype(np.uint8)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return write_image(rows_grid([("views, target in yellow", rgb), ("predicted heatmap", hm)], contract.VIEWS,
                          title=f"{batch['instruction'][0]}", scale=max(1, 160 // s)), path)
