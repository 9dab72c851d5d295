"""export rvt: a policy.pt or encoder.pt (or its run folder) -> an RVT checkpoint that RVT's own
code loads (mvpdata.policies.rvt.rvt_io holds the layout: keys under mvt1.*, {"epoch", "model_state"})."""

from __future__ import annotations

from pathlib import Path

from mvpdata import contract
from mvpdata.core.outputs import check_output_path
from mvpdata.models.rvt import RVTMVT
from mvpdata.policies.rvt.files import POLICY_NAME, build_policy, load_policy
from mvpdata.policies.rvt.rvt_io import PREFIX, write_rvt_checkpoint


def export_rvt(source: str | Path, out: str | Path, *, pretrained_proprio: bool = False,
               seed: int = 0) -> tuple[Path, list[str]]:
    """Write source (a policy.pt or encoder.pt, or their run folders) as an RVT checkpoint.

    An encoder's fc_bef_attn proprio-half input columns are written as a fresh network drawn from
    seed has them, as `train policy --encoder` starts them (pretraining tuned them to the position
    encoding, not to proprioception: docs/log/2026-12-20-15-fresh-proprio-columns.md), so that RVT started
    from the file begins where `train policy --encoder ... --seed seed` does; pretrained_proprio
    writes them as pretraining left them. A policy's file is written as it is.

    Returns (path, missing): missing lists the RVT keys the file lacks (for an encoder: the action
    decoder's and heads'; load it with strict=False)."""
    from mvpdata.policies.rvt.files import ENCODER_NAME, load_encoder

    source = Path(source)
    name = source.name if source.is_file() else None
    # the file written is an output like any other: never the model file itself, nor inside the run
    # folder that holds it (its manifest vouches for what is there)
    model_file = source / (POLICY_NAME if (source / POLICY_NAME).is_file() else ENCODER_NAME) if source.is_dir() else source
    run_dir = model_file.parent if (model_file.parent / contract.MANIFEST_NAME).is_file() else None
    check_output_path(Path(out), [p for p in (source, model_file, run_dir) if p is not None])
    is_policy = name == POLICY_NAME or (source.is_dir() and (source / POLICY_NAME).is_file())
    if is_policy:
        if pretrained_proprio:
            raise ValueError(f"{source}: a policy's weights are exported as trained; "
                             "pretrained_proprio applies to an encoder.pt")
        model, _ = load_policy(source)
        state, cfg = model.state_dict(), model.cfg
    elif name == ENCODER_NAME or (source.is_dir() and (source / ENCODER_NAME).is_file()) or source.is_file():
        enc = load_encoder(source)
        state, cfg = enc.state_dict(), enc.cfg
        if not pretrained_proprio:
            start = build_policy(cfg, state, seed=seed).state_dict()
            state = {k: start[k] for k in state}
    else:
        raise FileNotFoundError(f"{source}: neither a policy.pt nor an encoder.pt (nor a run folder holding one)")
    full = RVTMVT(cfg).state_dict()
    missing = [PREFIX + k for k in full if k not in state]
    return write_rvt_checkpoint(out, state, cfg), missing
