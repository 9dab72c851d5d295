"""Weights that travel between mvpdata and RVT (NVlabs/RVT).

RVT saves a checkpoint as {"epoch", "model_state", "optimizer_state", "lr_sched_state"}
(rvt/train.py save_agent), model_state being the state_dict of its `MVT` wrapper: RVT-1's single
network under the prefix `mvt1.` (the wrapper's renderer holds no parameters). RVT's loader
(rvt/utils/rvt_utils.py load_agent) calls `load_state_dict(model_state)`, strictly first.

mvpdata's RVTMVT has RVT's parameter names, so the conversion is the prefix alone; RVTEncoder's
keys are a subset of them (3D-MVP's encoder E). Every file is read with weights_only=True.
"""

from __future__ import annotations

from pathlib import Path

from mvpdata.configs.models import RVTConfig
from mvpdata.core.checkpoint import safe_load, save_checkpoint

PREFIX = "mvt1."


def to_rvt_state(state: dict) -> dict:
    """mvpdata state_dict (RVTMVT or RVTEncoder) -> the same tensors under RVT's wrapper names."""
    return {PREFIX + k: v for k, v in state.items()}


def from_rvt_state(model_state: dict, path: str | Path = "") -> dict:
    """RVT's model_state (keys mvt1.*) -> an RVTMVT state_dict; refuses two-stage (mvt2.*) models."""
    keys = list(model_state)
    other = [k for k in keys if not k.startswith(PREFIX)]
    if other:
        raise ValueError(f"{path}: keys outside {PREFIX!r} ({other[:3]}...): not an RVT-1 checkpoint "
                         "(RVT-2's two-stage networks are not supported)")
    return {k[len(PREFIX):]: v for k, v in model_state.items()}


def write_rvt_checkpoint(path: str | Path, state: dict, cfg: RVTConfig | None = None, *, epoch: int = 0) -> Path:
    """A file in RVT's checkpoint layout (no optimizer state: RVT's loader warns and goes on).
    cfg, if given, rides along as "mvpdata_config" (RVT's loader reads only the keys it knows):
    the number of heads cannot be read off the weights."""
    path = Path(path)
    ck = {"epoch": epoch, "model_state": to_rvt_state(state)}
    if cfg is not None:
        ck["mvpdata_config"] = cfg.to_dict()
    save_checkpoint(path, ck)
    return path


def read_rvt_checkpoint(path: str | Path) -> tuple[dict, RVTConfig]:
    """(RVTMVT state_dict, its config) from an RVT checkpoint (.pth with model_state), safely
    loaded; the config is the file's "mvpdata_config" if present, else read off the shapes."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    ck = safe_load(path)
    if not isinstance(ck, dict) or "model_state" not in ck:
        raise ValueError(f"{path}: not an RVT checkpoint (no 'model_state')")
    state = from_rvt_state(ck["model_state"], path)
    cfg = RVTConfig(**ck["mvpdata_config"]) if isinstance(ck.get("mvpdata_config"), dict) else infer_config(state, path)
    return state, cfg


def infer_config(state: dict, path: str | Path = "") -> RVTConfig:
    """The RVTConfig whose shapes an RVT-1-layout state_dict has (RVT's files carry no config)."""
    try:
        pe = state["pos_encoding"].shape  # (1, V g g, 2 im)
        im = state["input_preprocess.conv2d.weight"].shape[0]
        patch = state["patchify.conv2d.weight"].shape[-1]
        attn = state["fc_bef_attn.linear.weight"].shape[0]
        inner = state["layers.0.0.fn.to_q.weight"].shape[0]
        depth = 1 + max(int(k.split(".")[1]) for k in state if k.startswith("layers."))
        feat = state["feat_fc.4.weight"].shape[0]
        fc_in = state["feat_fc.0.weight"].shape[1]
        lang_dim = state["lang_preprocess.linear.weight"].shape[1]
        proprio = state["proprio_preprocess.linear.weight"].shape[1]
    except KeyError as exc:
        raise ValueError(f"{path}: missing {exc} (not an RVT-1 network)") from None
    num_img = fc_in // (3 * im)
    g = int(round((pe[1] // num_img) ** 0.5))
    # RVT's heads: 8 of 64 when the inner width is 512; else keep 64 per head
    heads = max(1, inner // 64)
    return RVTConfig(depth=depth, img_size=g * patch, num_img=num_img, proprio_dim=proprio, lang_dim=lang_dim,
                     feat_dim=feat, im_channels=im, attn_dim=attn, attn_heads=heads, attn_dim_head=inner // heads,
                     img_patch_size=patch, final_dim=im)


