"""The learning commands: train mae, train policy, eval, and export (lerobot, rvt)."""

from __future__ import annotations

from pathlib import Path

import click

from mvpdata import contract
from mvpdata.cli.common import defaults, fail, main, overwrite_option, parse_indices, perturb_value, quiet_option, reported_errors
from mvpdata.config import (NO_VALIDATION, RVT_RECIPE, SMALL_DECODER, DemoParams, ExportParams, ImportParams, MaeConfig,
                            MaeParams, PointParams, PolicyParams, TrainConfig, ViewParams)

#: the defaults every option below shows and passes on: read from the settings, never restated
_TC, _MAE, _MP, _PP = (defaults(c) for c in (TrainConfig, MaeConfig, MaeParams, PolicyParams))
_PT, _VP, _DP, _IP, _EP = (defaults(c) for c in (PointParams, ViewParams, DemoParams, ImportParams, ExportParams))



@main.group("train")
def train() -> None:
    """Train models: `train mae` pretrains the MVT encoder as a masked autoencoder on a views store;
    `train policy` finetunes it, with an action decoder, on demonstrations."""


def _precision(spec: str, device: str, quiet: bool) -> str:
    """--precision as the run trains in it: auto measured here (and said)."""
    from mvpdata.train.flops import resolve_precision

    chosen = resolve_precision(spec, device)
    if spec == "auto" and not quiet:
        click.echo(f"--precision auto: {chosen} (the faster matmul on {device} here)", err=True)
    return chosen


@train.command("mae")
@click.option("--views", "views_path", required=True,
              help="A views store from render-views; several as one: a glob ('data/views-*.zarr') or a comma list.")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Run folder (checkpoints, logs, encoder.pt).")
@click.option("--arch", "model_size", type=click.Choice(["small", "rvt", "3dmvp"]), default=_MP.arch, show_default=True,
              help="Network whose encoder is pretrained: small (RVT's at a CPU size), rvt (RVT-1), 3dmvp (the "
                   "paper's: 8 encoder layers of 1024, patch 10).")
@click.option("--masking", type=click.Choice(["rgb", "all"]), default=_MAE.masking, show_default=True,
              help="Hide only the RGB of masked patches (the paper's best) or every channel.")
@click.option("--mask-ratio", default=_MAE.mask_ratio, show_default=True, type=click.FloatRange(min=0, max=1, min_open=True, max_open=True), help="Share of each view's patches masked.")
@click.option("--loss-on", type=click.Choice(["masked", "all"]), default=_MAE.loss_on, show_default=True,
              help="Average the squared error over masked patches (MAE) or over every patch.")
@click.option("--decoder-dim", default=None, type=click.IntRange(min=1), help=f"MAE decoder width [{_MAE.decoder_dim}; small: {SMALL_DECODER['decoder_dim']}].")
@click.option("--decoder-depth", default=_MAE.decoder_depth, show_default=True, type=click.IntRange(min=0))
@click.option("--decoder-heads", default=None, type=click.IntRange(min=1), help=f"[{_MAE.decoder_heads}; small: {SMALL_DECODER['decoder_heads']}]")
@click.option("--steps", default=_TC.steps, show_default=True, type=click.IntRange(min=1), help="Optimiser steps.")
@click.option("--epochs", default=None, type=click.FloatRange(min=0, min_open=True), help="Passes over the training samples instead of --steps (the paper: 15).")
@click.option("--batch-size", default=_TC.batch_size, show_default=True, type=click.IntRange(min=1))
@click.option("--lr", default=_TC.lr, show_default=True)
@click.option("--min-lr", default=_TC.min_lr, show_default=True)
@click.option("--warmup", default=_TC.warmup, show_default=True, type=click.IntRange(min=0), help="Linear warm-up steps, then cosine decay.")
@click.option("--weight-decay", default=_TC.weight_decay, show_default=True)
@click.option("--precision", type=click.Choice(["fp32", "bf16", "auto"]), default=_TC.precision, show_default=True,
              help="bf16: the forward pass under autocast (fast only where the CPU or GPU has bf16 units; not "
                   "bit-equal to fp32). auto: whichever a matmul measures faster here (docs/benchmarks.md).")
@click.option("--val-fraction", default=_MP.val_fraction, show_default=True, type=click.FloatRange(min=0, max=1, max_open=True), help="Share of objects held out (by uid) for validation.")
@click.option("--eval-every", default=_TC.eval_every, show_default=True, type=click.IntRange(min=1))
@click.option("--ckpt-every", default=_TC.ckpt_every, show_default=True, type=click.IntRange(min=1))
@click.option("--log-every", default=_TC.log_every, show_default=True, type=click.IntRange(min=1))
@click.option("--seed", default=_TC.seed, show_default=True)
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=0), help="DataLoader workers (the result does not depend on it).")
@click.option("--device", default="cpu", show_default=True, help="cpu, cuda, cuda:1, ...")
@overwrite_option
@quiet_option
def train_mae_cmd(views_path, out, model_size, masking, mask_ratio, loss_on, decoder_dim, decoder_depth, decoder_heads,
                  steps, epochs, batch_size, lr, min_lr, warmup, weight_decay, precision, val_fraction, eval_every,
                  ckpt_every, log_every, seed, workers, device, overwrite, quiet):
    """Pretrain the multi-view encoder as a masked autoencoder (3D-MVP) on a views store.

    Resumes from the run folder's last checkpoint; a finished run is left as it is."""
    from mvpdata.config import mae_config
    from mvpdata.train.mae import train_mae

    with reported_errors():
        mae = mae_config(model_size, masking=masking, mask_ratio=mask_ratio, loss_on=loss_on, decoder_dim=decoder_dim,
                         decoder_depth=decoder_depth, decoder_heads=decoder_heads)
        cfg = TrainConfig(steps=steps, batch_size=batch_size, lr=lr, min_lr=min_lr, warmup=warmup,
                          weight_decay=weight_decay, seed=seed, eval_every=eval_every, ckpt_every=ckpt_every,
                          log_every=log_every, precision=_precision(precision, device, quiet))
        views_path = views_path.split(",") if "," in views_path else views_path
        man = train_mae(views_path, out, params=MaeParams(arch=model_size, mae=mae, val_fraction=val_fraction),
                        train=cfg, epochs=epochs, workers=workers, device=device, overwrite=overwrite,
                        progress=not quiet)
    s = man["summary"]
    val = f", validation loss {s['final_val_loss']:.4f}" if s.get("final_val_loss") is not None else ""
    click.echo(f"{out}: {s['steps']} steps, loss {s['final_loss']:.4f}{val}; encoder in {out / 'encoder.pt'}")


def shares(text: str, option: str) -> float | tuple[float, float, float]:
    """A share of the bounds' extent for every axis ("0.125") or per axis ("0.125,0.125,0"), each >= 0."""
    try:
        vals = [float(v) for v in str(text).split(",")]
    except ValueError:
        raise click.BadParameter(f"{text!r}: give one number or three, x,y,z", param_hint=option) from None
    if len(vals) not in (1, 3) or any(v < 0 for v in vals):
        raise click.BadParameter(f"{text!r}: give one number or three, x,y,z, none below 0", param_hint=option)
    return vals[0] if len(vals) == 1 else (vals[0], vals[1], vals[2])


@train.command("policy")
@click.option("--demos", required=True,
              help="A demos store from collect-demos; several as one: a glob ('data/demos-*.zarr') or a comma list.")
@click.option("--out", required=True, type=click.Path(path_type=Path), help="Run folder (policy.pt, checkpoints, logs).")
@click.option("--encoder", default=None, type=click.Path(exists=True, path_type=Path),
              help="Start the encoder from train mae's encoder.pt (or its run folder): 3D-MVP. Else from scratch.")
@click.option("--init-rvt", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Start every weight from an RVT checkpoint (RVT's model_*.pth or `mvpdata export rvt`'s file).")
@click.option("--pretrained-proprio", is_flag=True,
              help="With --encoder: load fc_bef_attn's proprio-half columns too, as pretraining left them "
                   "(tuned to the position encoding); by default they start fresh, as from scratch. docs/policy.md.")
@click.option("--arch", type=click.Choice(["rvt", "small", "3dmvp"]), default=_PP.arch, show_default=True,
              help="Network when starting from scratch: rvt (RVT-1), small (RVT's at a CPU size), 3dmvp (the paper's).")
@click.option("--image-size", default=_PP.image_size, show_default=True, type=click.IntRange(min=1), help="Virtual view size in pixels.")
@click.option("--patch-size", default=None, type=click.IntRange(min=1),
              help="Patch size in pixels when starting from scratch [the arch's: 11, RVT's at 220 px]; must divide --image-size.")
@click.option("--no-augment", is_flag=True, help="No SE(3) augmentation of cloud and action.")
@click.option("--no-time", is_flag=True,
              help="Hold the proprioception's time input at 0 in training and eval, so that the policy cannot "
                   "read the keyframe index (an ablation; RVT feeds it). docs/policy.md.")
@click.option("--aug-translation", default=str(_PP.aug_translation), show_default=True, metavar="S|X,Y,Z",
              help="SE(3) augmentation: largest shift, as a share of the bounds' extent, on every axis or per "
                   "axis x,y,z (RVT's transform_augmentation_xyz: 0.125 on each).")
@click.option("--aug-yaw", default=_PP.aug_yaw, show_default=True, type=click.FloatRange(min=0, max=180),
              help="SE(3) augmentation: largest yaw in degrees (RVT: 45).")
@click.option("--img-aug", default=_PP.img_aug, show_default=True, help="RVT's image noise: its largest amplitude (0: none).")
@click.option("--text", type=click.Choice(list(contract.TEXT_ENCODERS)), default=_PP.text, show_default=True,
              help="Instruction embeddings for RVT's (77, 512) language slot: hashed words (offline), context "
                   "(the hashed words with the sentence at every token, as CLIP's outputs have it; offline), lexicon "
                   "(context whose colour words carry their RGB; offline), or clip "
                   "(RVT's: CLIP RN50's text transformer on --clip-weights). docs/policy.md.")
@click.option("--clip-weights", default=None, type=click.Path(exists=True, dir_okay=False),
              help="CLIP's weights file (OpenAI's RN50.pt, or a state_dict file); implies --text clip.")
@click.option("--clip-vocab", default=None, type=click.Path(exists=True, dir_okay=False),
              help="CLIP's BPE vocabulary (bpe_simple_vocab_16e6.txt.gz) [beside --clip-weights].")
@click.option("--steps", default=None, type=click.IntRange(min=1),
              help="Optimiser steps [RVT's schedule: 15 epochs of 160,000 samples, i.e. 2,400,000 / --batch-size].")
@click.option("--epochs", default=None, type=click.FloatRange(min=0, min_open=True), help="Passes over the samples instead of --steps.")
@click.option("--batch-size", default=RVT_RECIPE["batch_size"], show_default=True, type=click.IntRange(min=1))
@click.option("--snapshots", default=None,
              help="Comma-separated steps at which a policy file is also kept (policy-<step>.pt), for learning curves.")
@click.option("--optimizer", type=click.Choice(["lamb", "adamw"]), default=RVT_RECIPE["optimizer"], show_default=True)
@click.option("--lr", default=RVT_RECIPE["lr"], show_default=True, help="Learning rate (per sample: times the batch size, as RVT).")
@click.option("--min-lr", default=RVT_RECIPE["min_lr"], show_default=True, help="Where the cosine heads (per sample too).")
@click.option("--lr-absolute", is_flag=True, help="Take --lr and --min-lr as they are, not per sample.")
@click.option("--warmup", default=RVT_RECIPE["warmup"], show_default=True, type=click.IntRange(min=0))
@click.option("--cosine-span", type=click.Choice(["total", "after_warmup"]), default=RVT_RECIPE["cosine_span"], show_default=True,
              help="total: RVT's cosine period of all steps (it stops short of --min-lr); after_warmup: reach it.")
@click.option("--encoder-lr-scale", default=1.0, show_default=True, type=click.FloatRange(min=0, min_open=True),
              help="Multiply --lr and --min-lr by this for the encoder's pretrained weights (with --encoder or "
                   "--init-rvt); 1: one rate for all, as RVT and the paper.")
@click.option("--weight-decay", default=RVT_RECIPE["weight_decay"], show_default=True, help="RVT's lambda_weight_l2 (every parameter with LAMB).")
@click.option("--grad-clip", default=RVT_RECIPE["grad_clip"], show_default=True, help="Clip the gradient norm (0: never, as RVT).")
@click.option("--precision", type=click.Choice(["fp32", "bf16", "auto"]), default=_TC.precision, show_default=True,
              help="bf16: the forward pass under autocast (fast only where the CPU or GPU has bf16 units; not "
                   "bit-equal to fp32). auto: whichever a matmul measures faster here (docs/benchmarks.md).")
@click.option("--ckpt-every", default=_TC.ckpt_every, show_default=True, type=click.IntRange(min=1))
@click.option("--log-every", default=_TC.log_every, show_default=True, type=click.IntRange(min=1))
@click.option("--seed", default=_TC.seed, show_default=True)
@click.option("--workers", default=2, show_default=True, type=click.IntRange(min=0), help="DataLoader workers (the result does not depend on it).")
@click.option("--device", default="cpu", show_default=True)
@overwrite_option
@quiet_option
def train_policy_cmd(demos, out, encoder, init_rvt, pretrained_proprio, arch, image_size, patch_size, no_augment, no_time, aug_translation, aug_yaw, img_aug, text, clip_weights,
                     clip_vocab, steps, epochs,
                     batch_size, snapshots, optimizer, lr, min_lr, lr_absolute, warmup, cosine_span, encoder_lr_scale,
                     weight_decay, grad_clip, precision, ckpt_every, log_every, seed, workers, device, overwrite, quiet):
    """Train RVT's network on demonstrations as RVT trains it (from scratch, from a 3D-MVP encoder,
    or from an RVT checkpoint), rendering its views on the fly. Resumes from the run folder's last
    checkpoint. Defaults: RVT-1's recipe (docs/policy.md lists each and every difference)."""
    from mvpdata.config import rvt_train_config
    from mvpdata.train.policy import train_policy

    with reported_errors():
        text = "clip" if clip_weights else text
        aug_translation = shares(aug_translation, "--aug-translation")
        params = PolicyParams(arch=arch, image_size=image_size, patch_size=patch_size, augment=not no_augment, aug_translation=aug_translation,
                              aug_yaw=aug_yaw, img_aug=img_aug, text=text,
                              clip_weights=clip_weights, clip_vocab=clip_vocab, time_input=not no_time)
        from mvpdata.config import rvt_steps
        from mvpdata.train.dist import world

        steps = steps if steps is not None else rvt_steps(batch_size, world()[1])
        cfg = rvt_train_config(steps=steps, batch_size=batch_size, optimizer=optimizer, lr=lr, min_lr=min_lr,
                               lr_scale="absolute" if lr_absolute else "per_sample", warmup=warmup,
                               cosine_span=cosine_span, pretrained_lr_scale=encoder_lr_scale, weight_decay=weight_decay,
                               grad_clip=grad_clip, seed=seed, ckpt_every=ckpt_every, log_every=log_every,
                               eval_every=NO_VALIDATION, precision=_precision(precision, device, quiet))
        try:
            snaps = tuple(int(x) for x in snapshots.split(",")) if snapshots else ()
        except ValueError:
            raise ValueError(f"--snapshots {snapshots!r}: give whole step numbers, e.g. 600,1200") from None
        demos = demos.split(",") if "," in demos else demos
        man = train_policy(demos, out, params=params, encoder=encoder, init_rvt=init_rvt, train=cfg, epochs=epochs,
                           workers=workers, device=device, overwrite=overwrite, progress=not quiet, snapshots=snaps,
                           pretrained_proprio=pretrained_proprio)
    s = man["summary"]
    click.echo(f"{out}: {s['steps']} steps on {s['samples']} samples of {', '.join(s['tasks'])}, loss {s['final_loss']:.4f}; "
               f"policy in {out / 'policy.pt'}")


@main.group("export")
def export_group() -> None:
    """Write mvpdata's weights and data in other projects' layouts (RVT, LeRobot)."""


@export_group.command("lerobot")
@click.argument("demos", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--out", required=True, type=click.Path(path_type=Path), help="The dataset folder to write.")
@click.option("--episodes", default=_EP.episodes, help="Store episode indices to export, e.g. 0,3,5-9 [every successful one].")
@click.option("--cameras", default=_EP.cameras, help="Comma-separated cameras to export as videos [all of the store's].")
@click.option("--fps", default=_EP.fps, show_default=True, type=click.IntRange(min=1), help="Frames per second in the videos and timestamps.")
@click.option("--vcodec", type=click.Choice(["libsvtav1", "h264"]), default=_EP.vcodec, show_default=True,
              help="Video codec (LeRobot's default: libsvtav1, i.e. AV1).")
@click.option("--crf", default=_EP.crf, show_default=True, type=click.IntRange(min=0, max=63), help="Video quality (LeRobot's: 30).")
@overwrite_option
@quiet_option
def export_lerobot_cmd(demos, out, episodes, cameras, fps, vcodec, crf, overwrite, quiet):
    """A demos store as a LeRobot dataset (codebase_version v3.0, as LeRobot 0.4.4 writes it):
    joint state, gripper pose, the next keyframe's action, one video per camera, the instruction
    as the task. Open it with LeRobotDataset(repo_id, root=OUT). docs/lerobot.md."""
    from mvpdata.config import ExportParams
    from mvpdata.stages.export_lerobot import export_lerobot

    with reported_errors():
        eps = parse_indices(episodes, "--episodes") if episodes is not None else None
        params = ExportParams(fps=fps, vcodec=vcodec, crf=crf, episodes=eps,
                              cameras=tuple(c.strip() for c in cameras.split(",")) if cameras is not None else None)
        man = export_lerobot(demos, out, params=params, overwrite=overwrite, progress=not quiet)
    s = man["summary"]
    click.echo(f"{out}: LeRobot {s['codebase_version']} dataset, {s['episodes']} episodes, {s['frames']} frames, "
               f"{s['tasks']} tasks, videos of {', '.join(s['cameras'])}")


@export_group.command("rvt")
@click.argument("source", type=click.Path(exists=True, path_type=Path))
@click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path), help="The .pth file to write.")
@click.option("--pretrained-proprio", is_flag=True,
              help="For an encoder: write fc_bef_attn's proprio-half columns as pretraining left them "
                   "(by default they are a fresh draw, as train policy --encoder starts them).")
@click.option("--seed", default=0, show_default=True, type=int,
              help="For an encoder: the seed of the fresh proprio-half columns (train policy's --seed draws the same).")
def export_rvt_cmd(source, out, pretrained_proprio, seed):
    """A policy.pt or encoder.pt (or its run folder) as an RVT checkpoint: {"epoch", "model_state"}
    with the weights under RVT's names (mvt1.*). A policy's file loads into RVT's MVT strictly; an
    encoder's with strict=False, the keys it lacks printed here; its fc_bef_attn columns that
    receive the proprioception start fresh, as in train policy --encoder (docs/policy.md)."""
    from mvpdata.stages.export_rvt import export_rvt

    with reported_errors():
        path, missing = export_rvt(source, out, pretrained_proprio=pretrained_proprio, seed=seed)
    if missing:
        click.echo(f"{path}: the encoder E; RVT's network also has {len(missing)} keys it lacks "
                   f"(load with strict=False): " + ", ".join(missing))
    else:
        click.echo(f"{path}: every weight of RVT's network (loads strictly)")


@main.command("eval")
@click.option("--policy", default=None, type=click.Path(exists=True, path_type=Path),
              help="train policy's policy.pt or its run folder.")
@click.option("--expert", is_flag=True, help="Evaluate the scripted experts instead (checks the harness).")
@click.option("--oracle-size", default=None, type=click.IntRange(min=1),
              help="With --expert: pass the experts' actions through the policy's action representation at "
                   "this view size (the success a perfect policy would reach).")
@click.option("--tasks", default=None, help="Comma-separated task names, or 'all'.")
@click.option("--episodes", default=25, show_default=True, type=click.IntRange(min=1), help="Episodes per task (seeds of --split).")
@click.option("--split", default="test", show_default=True, type=click.Choice(list(contract.EVAL_SPLITS)),
              help="Whose episodes: val for every choice (recipe, steps, checkpoint), test for the final table of a finished one.")
@click.option("--episodes-of", default=None, type=click.Path(exists=True, path_type=Path),
              help="Run the episodes of this demos store instead (their seeds, of the train split): does the "
                   "policy reproduce what it was trained on? --tasks then selects among them.")
@click.option("--out", required=True, type=click.Path(path_type=Path))
@click.option("--max-steps", default=25, show_default=True, type=click.IntRange(min=1), help="Keyframe actions allowed per episode.")
@click.option("--perturb", default=None, callback=perturb_value, help="A COLOSSEUM factor or all_mixed (see collect-demos).")
@click.option("--seed", default=0, show_default=True)
@click.option("--device", default="cpu", show_default=True)
@overwrite_option
@click.option("--clip-weights", default=None, type=click.Path(exists=True, dir_okay=False),
              help="For a policy trained with --text clip: its CLIP weights file, if no longer where training read it.")
@click.option("--clip-vocab", default=None, type=click.Path(exists=True, dir_okay=False))
@click.option("--workers", default=1, show_default=True, type=click.IntRange(min=1),
              help="Episodes run in this many processes (one thread each); the results do not depend on it.")
@click.option("--instruction", default="own", show_default=True, type=click.Choice(list(contract.INSTRUCTIONS)),
              help="swapped: tell each episode another variation's instruction (half its task's variations on) "
                   "and judge it by its own, to measure grounding: the drop from own is how far the words are followed.")
@quiet_option
def eval_cmd(policy, expert, oracle_size, tasks, episodes, split, episodes_of, out, max_steps, perturb, seed, device, overwrite,
             clip_weights, clip_vocab, workers, instruction, quiet):
    """Run a policy closed loop in the simulator; write success rates (results.json, success.png).

    An interrupted evaluation resumes: episodes already in out/results.jsonl are not run again."""
    from mvpdata.stages.eval import evaluate

    if (policy is None) == (not expert):
        fail(ValueError("give --policy or --expert"))
    with reported_errors():
        from mvpdata.sim.tasks import TASKS

        if tasks is None and episodes_of is None:
            raise ValueError("give --tasks (or --episodes-of)")
        if tasks is None or tasks.strip() == "all":
            names = [] if episodes_of is not None else sorted(TASKS)
        else:
            names = [t.strip() for t in tasks.split(",")]
        if episodes_of is not None and split != "test":
            raise ValueError("--split and --episodes-of: the episodes of a demos store are its own (train split)")
        man = evaluate(policy, out, tasks=names, episodes=episodes, split=split, seed=seed, episodes_of=episodes_of,
                       max_steps=max_steps, device=device, perturb=perturb, expert=expert, oracle_size=oracle_size,
                       overwrite=overwrite, progress=not quiet, clip_weights=clip_weights, clip_vocab=clip_vocab,
                       workers=workers, instruction=instruction)
    for name, row in man["summary"]["table"].items():
        click.echo(f"  {name:<32} {row['successes']:>3}/{row['episodes']:<3} {row['success_rate']:5.1f}%")
    click.echo(f"{out}: results.json, success.png")


