"""The learning commands: train mae, train policy, eval, and export (lerobot, rvt). Their options
are generated from their settings (mvpdata.configs.commands)."""

from __future__ import annotations

from dataclasses import replace

import click

from mvpdata.cli.common import fail, main, perturbation, reported_errors
from mvpdata.cli.options import settings_command
from mvpdata.configs import commands as C


@main.group("train")
def train() -> None:
    """Train models: `train mae` pretrains the MVT encoder as a masked autoencoder on a views store;
    `train policy` finetunes it, with an action decoder, on demonstrations."""


def _stores(text: str) -> str | list[str]:
    """One store, a glob, or a comma list of them."""
    return text.split(",") if "," in text else text


@settings_command(train, "mae", C.TrainMae)
def train_mae_cmd(a: C.TrainMae) -> None:
    """Pretrain the multi-view encoder as a masked autoencoder (3D-MVP) on a views store.

    Resumes from the run folder's last checkpoint; a finished run is left as it is."""
    from mvpdata.configs.train import MaeParams, mae_config
    from mvpdata.train.mae import train_mae

    with reported_errors():
        mae = mae_config(a.arch, masking=a.masking, mask_ratio=a.mask_ratio, loss_on=a.loss_on, decoder_dim=a.decoder_dim,
                         decoder_depth=a.decoder_depth, decoder_heads=a.decoder_heads)
        man = train_mae(_stores(a.views), a.out, params=MaeParams(arch=a.arch, mae=mae, val_fraction=a.val_fraction),
                        train=a.train, epochs=a.epochs, workers=a.how.workers, device=a.how.device,
                        overwrite=a.how.overwrite, progress=not a.how.quiet)
    s = man["summary"]
    val = f", validation loss {s['final_val_loss']:.4f}" if s.get("final_val_loss") is not None else ""
    click.echo(f"{a.out}: {s['steps']} steps, loss {s['final_loss']:.4f}{val}; encoder in {a.out / 'encoder.pt'}")


@settings_command(train, "policy", C.TrainPolicy)
def train_policy_cmd(a: C.TrainPolicy) -> None:
    """Train RVT's network on demonstrations as RVT trains it (from scratch, from a 3D-MVP encoder,
    or from an RVT checkpoint), rendering its views on the fly. Resumes from the run folder's last
    checkpoint. Defaults: RVT-1's recipe (docs/policy.md lists each and every difference)."""
    from mvpdata.train.policy import train_policy

    with reported_errors():
        man = train_policy(_stores(a.demos), a.out, params=a.params, encoder=a.encoder, init_rvt=a.init_rvt,
                           train=a.train, epochs=a.epochs, workers=a.how.workers, device=a.how.device,
                           overwrite=a.how.overwrite, progress=not a.how.quiet, snapshots=a.snapshots,
                           pretrained_proprio=a.pretrained_proprio)
    s = man["summary"]
    click.echo(f"{a.out}: {s['steps']} steps on {s['samples']} samples of {', '.join(s['tasks'])}, loss "
               f"{s['final_loss']:.4f}; policy in {a.out / 'policy.pt'}")


@main.group("export")
def export_group() -> None:
    """Write mvpdata's weights and data in other projects' layouts (RVT, LeRobot)."""


@settings_command(export_group, "lerobot", C.ExportLeRobot)
def export_lerobot_cmd(a: C.ExportLeRobot) -> None:
    """A demos store as a LeRobot dataset (codebase_version v3.0, as LeRobot 0.4.4 writes it):
    joint state, gripper pose, the next keyframe's action, one video per camera, the instruction
    as the task. Open it with LeRobotDataset(repo_id, root=OUT). docs/lerobot.md."""
    from mvpdata.stages.export_lerobot import export_lerobot

    with reported_errors():
        man = export_lerobot(a.demos, a.out, params=a.params, overwrite=a.overwrite, progress=not a.quiet)
    s = man["summary"]
    click.echo(f"{a.out}: LeRobot {s['codebase_version']} dataset, {s['episodes']} episodes, {s['frames']} frames, "
               f"{s['tasks']} tasks, videos of {', '.join(s['cameras'])}")


@settings_command(export_group, "rvt", C.ExportRVT)
def export_rvt_cmd(a: C.ExportRVT) -> None:
    """A policy.pt or encoder.pt (or its run folder) as an RVT checkpoint: {"epoch", "model_state"}
    with the weights under RVT's names (mvt1.*). A policy's file loads into RVT's MVT strictly; an
    encoder's with strict=False, the keys it lacks printed here; its fc_bef_attn columns that
    receive the proprioception start fresh, as in train policy --encoder (docs/policy.md)."""
    from mvpdata.stages.export_rvt import export_rvt

    with reported_errors():
        path, missing = export_rvt(a.source, a.out, pretrained_proprio=a.pretrained_proprio, seed=a.seed)
    if missing:
        click.echo(f"{path}: the encoder E; RVT's network also has {len(missing)} keys it lacks "
                   f"(load with strict=False): " + ", ".join(missing))
    else:
        click.echo(f"{path}: every weight of RVT's network (loads strictly)")


@settings_command(main, "eval", C.Eval)
def eval_cmd(a: C.Eval) -> None:
    """Run a policy closed loop in the simulator; write success rates (results.json, success.png).

    An interrupted evaluation resumes: episodes already in out/results.jsonl are not run again."""
    from mvpdata.configs.indices import parse_names
    from mvpdata.sim.tasks import TASKS
    from mvpdata.stages.eval import evaluate

    if (a.policy is None) == (not a.expert):
        fail(ValueError("give --policy or --expert"))
    with reported_errors():
        if a.tasks is None and a.episodes_of is None:
            raise ValueError("give --tasks (or --episodes-of)")
        # no --tasks with --episodes-of: every task of that store
        names = parse_names(a.tasks or "all", () if a.episodes_of is not None else TASKS)
        if a.episodes_of is not None and a.params.split != "test":
            raise ValueError("--split and --episodes-of: the episodes of a demos store are its own (train split)")
        params = replace(a.params, perturb=perturbation(a.params.perturb))
        man = evaluate(a.policy, a.out, tasks=names, params=params, expert=a.expert, episodes_of=a.episodes_of,
                       device=a.device, overwrite=a.overwrite, progress=not a.quiet, clip_weights=a.clip_weights,
                       clip_vocab=a.clip_vocab, workers=a.workers, batch=a.batch,
                       save_frames=a.save_frames)
    for name, row in man["summary"]["table"].items():
        click.echo(f"  {name:<32} {row['successes']:>3}/{row['episodes']:<3} {row['success_rate']:5.1f}%")
    click.echo(f"{a.out}: results.json, success.png")
