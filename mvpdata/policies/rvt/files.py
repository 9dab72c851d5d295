"""The policy's files: building RVT's network (fresh, from train mae's encoder or from a whole
network's weights), saving and loading policy.pt and encoder.pt, the settings a trained policy's
inputs need (policy_params) and the instruction embedder it was trained with (policy_text_encoder).
RVT's own checkpoints are read and written in rvt_io."""

from __future__ import annotations

from pathlib import Path

import torch

from mvpdata import contract
from mvpdata.configs.models import RVTConfig
from mvpdata.configs.train import PolicyParams
from mvpdata.core.checkpoint import read_model_file, save_checkpoint
from mvpdata.core.seeds import seed_for
from mvpdata.models.rvt import RVTMVT, RVTEncoder

POLICY_NAME = "policy.pt"



def policy_params(info: dict) -> PolicyParams:
    """The PolicyParams a trained policy's inputs need (its policy.pt's info): view size, text
    encoder, time input."""
    files = info.get("text_files") or {}
    return PolicyParams(image_size=info["image_size"], text=info.get("text", "hashed"),
                        clip_weights=files.get("clip_weights", {}).get("path"),
                        clip_vocab=files.get("clip_vocab", {}).get("path"), time_input=info.get("time_input", True))



def build_policy(cfg: RVTConfig, encoder_state: dict | None = None, *, init_state: dict | None = None,
                 seed: int = 0, pretrained_proprio: bool = False) -> RVTMVT:
    """A fresh network (initial weights drawn from seed); encoder_state (train mae's encoder) or
    init_state (a whole network's, e.g. from an RVT checkpoint) replace its weights if given.

    With encoder_state, fc_bef_attn's proprio-half input columns keep their fresh values (as from
    scratch): pretraining has no proprioception and feeds zeros there, so those columns learnt to
    read only the position encoding's proprio half, and a policy that starts from them reads the
    proprioception less (docs/policy.md, docs/log/2026-12-20-15-fresh-proprio-columns.md).
    pretrained_proprio: load them too (mvpdata's behaviour before that measurement)."""
    torch.manual_seed(seed_for("init", seed))
    model = RVTMVT(cfg)
    if pretrained_proprio and encoder_state is None:
        raise ValueError("pretrained_proprio loads part of a pretrained encoder: give encoder_state")
    if encoder_state is not None:
        w = model.fc_bef_attn.linear.weight
        kept = w.detach()[:, cfg.im_channels:].clone()
        model.load_encoder(encoder_state)
        if not pretrained_proprio:
            with torch.no_grad():
                w[:, cfg.im_channels:] = kept
    if init_state is not None:
        model.load_state_dict(init_state, strict=True)
    return model



def save_policy(path: Path, model: RVTMVT, info: dict) -> None:
    save_checkpoint(path, {"format": contract.POLICY_FORMAT, "version": contract.POLICY_FORMAT_VERSION,
                           "config": model.cfg.to_dict(), "state_dict": model.state_dict(), "info": info})



def load_policy(path: str | Path, map_location="cpu") -> tuple[RVTMVT, dict]:
    """(network in eval mode, info) from a policy.pt written by train policy (or its run folder)."""
    ck = read_model_file(path, POLICY_NAME, contract.POLICY_FORMAT, contract.POLICY_FORMAT_VERSION, "train policy",
                         map_location, min_version=2)
    model = RVTMVT(RVTConfig(**ck["config"]))
    model.load_state_dict(ck["state_dict"])
    return model.eval(), ck["info"]


ENCODER_NAME = "encoder.pt"



def save_encoder(path: Path, encoder: RVTEncoder, info: dict) -> None:
    """The encoder alone, with its sizes, atomically: what a policy starts from (load_encoder).
    Its state_dict keys are RVT's names for those parameters (mvpdata.models.rvt)."""
    save_checkpoint(path, {"format": contract.ENCODER_FORMAT, "version": contract.ENCODER_FORMAT_VERSION,
                           "config": encoder.cfg.to_dict(), "state_dict": encoder.state_dict(), "pretraining": info})



def load_encoder(path: str | Path, map_location="cpu") -> RVTEncoder:
    """An RVTEncoder with the weights of an encoder.pt written by train mae (or its run folder)."""
    ck = read_model_file(path, ENCODER_NAME, contract.ENCODER_FORMAT, contract.ENCODER_FORMAT_VERSION, "train mae",
                         map_location, min_version=2)
    enc = RVTEncoder(RVTConfig(**ck["config"]))
    enc.load_state_dict(ck["state_dict"])
    return enc


def policy_text_encoder(info: dict, clip_weights: str | Path | None = None, clip_vocab: str | Path | None = None):
    """The instruction embedder a policy was trained with (policy.pt's info): "hashed", or CLIP from
    the files it recorded (or the ones given, which must have the recorded sha256)."""
    from mvpdata.core.manifest import file_record
    from mvpdata.models.language import text_encoder

    text = info.get("text", "hashed")
    if text != "clip":
        return text_encoder(text)
    files = info.get("text_files", {})
    chosen = {}
    for key, given in (("clip_weights", clip_weights), ("clip_vocab", clip_vocab)):
        rec = files.get(key, {})
        path = Path(given) if given is not None else Path(rec.get("path", ""))
        if not path.is_file():
            raise FileNotFoundError(f"{path}: the policy was trained with CLIP's {key.split('_')[1]} file from "
                                    f"{rec.get('path')}; give --{key.replace('_', '-')}")
        if rec.get("sha256") and file_record(path)["sha256"] != rec["sha256"]:
            raise ValueError(f"{path}: not the CLIP {key.split('_')[1]} file the policy was trained with (sha256 differs)")
        chosen[key] = str(path)
    return text_encoder("clip", chosen["clip_weights"], chosen["clip_vocab"])
