"""`train mae`: pretrain the encoder E of RVT's network as a masked autoencoder on a views store (3D-MVP).

In: a views store from render-views (read in its stored form by DataLoader workers, decoded on the
training device). Out, in the run folder: encoder.pt (the encoder's weights and sizes, what
`train policy` starts from), ckpt.pt (the whole state, to resume), log.jsonl, curve.png,
recon.png (a held-out sample: masked input, reconstruction, original) and manifest.json.
Objects are held out whole for validation: a sample's split depends only on its uid.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import torch

from mvpdata import contract
from mvpdata.configs.models import arch_config
from mvpdata.configs.train import MaeParams, TrainConfig
from mvpdata.core import location as loc
from mvpdata.core.errors import StageError
from mvpdata.core.manifest import file_record, new_manifest, read_manifest
from mvpdata.core.outputs import check_input, finish_output, prepare_output
from mvpdata.core.runtime import check_device
from mvpdata.core.seeds import seed_for
from mvpdata.models.mae import MVTMAE
from mvpdata.policies.rvt.files import ENCODER_NAME, save_encoder
from mvpdata.train.dist import init_distributed, on_main
from mvpdata.train.flops import forward_flops
from mvpdata.train.loop import fit
from mvpdata.train.optim import resolve_train, train_identity

RECON_NAME = "recon.png"


def split_by_uid(uids: list[str], fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """(train, val) positions into uids: the round(fraction * objects) objects (at least one when
    fraction > 0 and there are two or more) with the smallest sha256 of their uid are held out,
    with every sample of theirs. Independent of the store's order and of the other objects' names."""
    names = sorted(set(uids))
    k = 0
    if fraction > 0 and len(names) >= 2:
        k = min(len(names) - 1, max(1, int(round(fraction * len(names)))))
    held = set(sorted(names, key=lambda u: hashlib.sha256(u.encode()).hexdigest())[:k])
    is_val = np.array([u in held for u in uids], bool)
    return np.nonzero(~is_val)[0], np.nonzero(is_val)[0]


def train_mae(views, out: str | Path, *, params: MaeParams = MaeParams(), train: TrainConfig = TrainConfig(),
              epochs: float | None = None, workers: int = 2, device: str = "cpu", overwrite: bool = False, progress: bool = True,
              stop_after: int | None = None) -> dict | None:
    """Pretrain (or resume, or find finished) a run; returns its manifest, None if stopped early.

    views: a views store, a glob pattern or a list of stores (shards read as one data set; the
    validation split is by uid, so it does not depend on how the objects were sharded)."""
    from mvpdata.store.common import expand_stores
    from mvpdata.store.views import collate_stored, decode_batch, open_views

    paths, out = expand_stores(views, "views store"), Path(out)
    views = paths[0]
    check_device(device)
    device = init_distributed(device)  # under torchrun: this rank's device
    for p in paths:
        check_input(p, "views store")
    ds = open_views(paths, decode=False)
    if len(ds) == 0:
        raise StageError(f"{views}: no successful samples to train on")
    size = int(ds.attrs["image_size"])
    try:
        enc_cfg = arch_config(params.arch, img_size=size, num_img=len(ds.views))
    except ValueError as exc:
        raise StageError(f"{views}: {exc}") from None
    uids = ds.uids
    train_idx, val_idx = split_by_uid(uids, params.val_fraction)
    if len(train_idx) == 0:
        raise StageError(f"{views}: every sample is held out; lower --val-fraction")
    train = resolve_train(train, epochs, len(train_idx), device, say=progress)
    src_mans = [read_manifest(p, items=False) for p in paths]  # their header and outputs
    outputs = src_mans[0]["outputs"] if len(paths) == 1 else [m["outputs"] for m in src_mans]
    identity = {"model": enc_cfg.to_dict(), "mae": params.mae.to_dict(), "train": train_identity(train),
                "val_fraction": params.val_fraction,
                "views": loc.identity(views) if len(paths) == 1 else [loc.identity(p) for p in paths],
                "views_hashes": hashlib.sha256(json.dumps(outputs, sort_keys=True).encode()).hexdigest()}
    done = on_main(prepare_output, out, identity, overwrite=overwrite, inputs=paths, stage="train-mae",
                   create=lambda: out.mkdir(parents=True))
    if done is not None:
        return done

    torch.manual_seed(seed_for("init", train.seed))  # the same initial weights for the same seed
    model = MVTMAE(enc_cfg, params.mae)
    names = ds.views

    n_tokens = enc_cfg.grid * enc_cfg.grid

    def loss_fn(m, batch, step, first=0):
        x = decode_batch(batch, names, device)
        noise = torch.stack([torch.rand(len(names), n_tokens, generator=torch.Generator().manual_seed(
            seed_for("mask", train.seed, step, first + i))) for i in range(len(x))]).to(x.device)
        return m(x, noise=noise)["loss"]

    val_batches = [val_idx[i:i + train.batch_size] for i in range(0, len(val_idx), train.batch_size)][:train.eval_batches]

    def evaluate(m) -> float:
        m.eval()
        losses = []
        with torch.no_grad():
            for j, idx in enumerate(val_batches):
                x = decode_batch(collate_stored([ds[int(i)] for i in idx]), names, device)
                g = torch.Generator().manual_seed(seed_for("val-mask", train.seed, j))
                losses.append(m(x, generator=g)["loss"].item() * len(idx))
        return float(sum(losses) / sum(len(b) for b in val_batches))

    x1 = decode_batch(collate_stored([ds[int(train_idx[0])]]), names, "cpu")
    flops = 3 * forward_flops(lambda: model(x1))  # a training step's model FLOPs per sample
    res = fit(model, ds, train_idx, loss_fn, train, out, evaluate=evaluate if val_batches else None, workers=workers,
              flops_per_sample=flops,
              device=device, collate=collate_stored, progress=progress, stop_after=stop_after,
              title=f"train mae: {params.arch}, masking {params.mae.masking}, {loc.name(views)}"
                    + (f" + {len(paths) - 1} more" if len(paths) > 1 else ""))
    if res.step < train.steps:
        return None
    return on_main(_finish_mae, model, ds, out, identity, params, train, res, paths, src_mans, uids, train_idx, val_idx,
                   workers, device, flops)


def _finish_mae(model, ds, out, identity, params, train, res, paths, src_mans, uids, train_idx, val_idx, workers,
                device, flops) -> dict:
    """What rank 0 writes at the end of train mae: encoder.pt, the reconstruction, the manifest."""
    info = {"views": identity["views"], "views_hashes": identity["views_hashes"], "masking": params.mae.masking,
            "steps": res.step, "seed": train.seed}
    save_encoder(out / ENCODER_NAME, model.encoder, info)
    sample = int(val_idx[0]) if len(val_idx) else int(train_idx[0])
    save_reconstruction(model, ds, sample, out / RECON_NAME, device=device, seed=train.seed)

    man = new_manifest("train-mae", {"arch": params.arch, **identity, "workers": workers, "device": str(device)},
                       seed=train.seed, source={"kind": "views", "path": identity["views"]})
    man["identity"] = identity
    man["inputs"] = [{"path": str(loc.join(p, contract.MANIFEST_NAME)), "outputs": m["outputs"]} for p, m in zip(paths, src_mans)]
    from mvpdata.train.dist import world

    man["summary"] = {"steps": res.step, "samples_seen": res.step * train.batch_size * world()[1],
                      "processes": world()[1], "train_samples": len(train_idx),
                      "val_samples": len(val_idx), "val_objects": len(set(uids[i] for i in val_idx)),
                      "parameters": sum(p.numel() for p in model.parameters()),
                      "encoder_parameters": sum(p.numel() for p in model.encoder.parameters()),
                      "final_loss": res.last_loss, "final_val_loss": res.last_val_loss,
                      "train_samples_per_s": res.train_samples_per_s, "data_wait_fraction": res.data_wait_fraction,
                      "model_flops_per_sample": flops,
                      "peak_flops": res.peak_flops, "mfu": res.mfu, "resumed_from": res.resumed_from}
    man["outputs"] = {ENCODER_NAME: file_record(out / ENCODER_NAME)}
    return finish_output(out, man)


def save_reconstruction(model: MVTMAE, ds, index: int, path: Path, *, device="cpu", seed: int = 0) -> Path:
    """PNG of one sample: per view, the masked input, the reconstruction and the original (RGB;
    depth rows too when every channel was masked)."""
    from mvpdata.core.files import write_image
    from mvpdata.ops.pictures import rows_grid
    from mvpdata.store.views import collate_stored, decode_batch

    item = ds[index]
    x = decode_batch(collate_stored([item]), ds.views, device)
    model.eval()
    with torch.no_grad():
        out = model(x, generator=torch.Generator().manual_seed(seed_for("recon", seed)))
        rec = model.reconstruct(x, out)[0].cpu()
    x = x[0].cpu()
    mask = out["mask"][0].cpu()
    shown = model.masked_input(x[None], mask[None])[0]
    rgb_at = [model.targets.index(c) for c in (3, 4, 5)]

    def rgb(a):  # (V, 3, H, W) in [0, 1] -> (V, H, W, 3) uint8
        return (a.clamp(0, 1).permute(0, 2, 3, 1).numpy() * 255 + 0.5).astype(np.uint8)

    inp = rgb(shown[:, contract.CH_RGB])
    if model.cfg.masking == "all":  # masked patches shown grey: nothing of them reaches the encoder
        e = model.encoder.cfg
        p = e.img_patch_size
        hide = mask.view(-1, e.grid, 1, e.grid, 1).expand(-1, -1, p, -1, p).reshape(-1, e.img_size, e.img_size)
        inp[hide.numpy()] = 128
    rows = [("masked input", inp), ("reconstruction", rgb(rec[:, rgb_at])), ("original", rgb(x[:, contract.CH_RGB]))]
    if model.cfg.masking == "all":
        d_at = model.targets.index(contract.CH_DEPTH)
        lo, hi = -1.0, 1.0

        def grey(d):
            g = ((d.clamp(lo, hi) - lo) / (hi - lo)).numpy()
            return np.repeat((255 - 255 * g)[..., None], 3, axis=-1).astype(np.uint8)

        rows += [("depth reconstructed", grey(rec[:, d_at])), ("depth original", grey(x[:, contract.CH_DEPTH]))]
    title = f"{item['uid']} (render {item['render']}), masking {model.cfg.masking}, ratio {model.cfg.mask_ratio}"
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return write_image(rows_grid(rows, ds.views, title=title, scale=max(1, 160 // x.shape[-1])), path)
