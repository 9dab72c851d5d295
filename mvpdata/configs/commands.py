"""One settings dataclass per command: all it takes, the stage's own settings nested (their fields
are the command's options), the rest (inputs, outputs, how it runs) beside them. The command line
is generated from these (mvpdata.cli.options) and a pipeline file's stage table is built into
them; each field's default is its only statement. Defaults that another settings class owns are
read from it (MaeConfig.masking; a nested TrainConfig with POLICY_TRAIN's defaults), never restated."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from mvpdata.configs.fields import how_keys, nested, setting
from mvpdata.configs.models import Arch
from mvpdata.configs.stages import (
    DemoParams,
    EvalParams,
    ExportParams,
    FrontCrops,
    ImportParams,
    PointParams,
    Selection,
    ViewParams,
)
from mvpdata.configs.train import POLICY_TRAIN, LossOn, MaeConfig, MaeParams, Masking, PolicyParams, TrainConfig

OUT_STORE = "Output zarr store (a folder)."


def _workers(default: int = 1, what: str = "Worker processes") -> object:
    return setting(default, min=0, how=True, help=f"{what} (the output does not depend on it).")


def _shard(what: str) -> object:
    return setting(None, help=f"Build only slice I of N (I/N, I counting from 0: 0 <= I < N) of the {what}; "
                              "`mvpdata merge` joins them.")


def _overwrite() -> object:
    return setting(False, how=True, help="Replace an output made with other settings or inputs (only one mvpdata "
                                         "wrote).")


def _quiet() -> object:
    return setting(False, how=True, help="No progress bar.")


@dataclass(frozen=True)
class HowItBuilds:
    """How a store's build runs, not what it holds: none of these enters its identity."""

    workers: int = _workers()
    max_failures: int | None = setting(None, min=0, how=True, help="Stop once more items than this have failed (what "
                                                         "finished is kept; rerun to resume).")
    overwrite: bool = _overwrite()
    quiet: bool = _quiet()


@dataclass(frozen=True)
class BuildObjaverse:
    """build-objaverse."""

    source: str = setting(None, required=True, help="builtin:pybullet, an Objaverse download root, or a folder of meshes.")
    out: Path | None = setting(None, help=OUT_STORE + " Required unless --select-to.")
    params: PointParams = nested(PointParams)
    selection: Selection = nested(Selection)
    lvis: str | None = setting(None, help="Objaverse: keep objects in these LVIS categories (comma-separated), or 'any'.")
    quality: Path | None = setting(None, exists=True, dir_okay=False,
                                   help="A CSV or parquet file of uid and score (e.g. Objaverse++'s quality scores).")
    shard: str | None = _shard("objects")
    uids: Path | None = setting(None, exists=True, dir_okay=False, help="A file with one uid per line: build only "
                                "these; or a selection written by --select-to (.parquet).")
    select_to: Path | None = setting(None, help="Write the objects the source and the selection rules give to this "
                                     ".parquet file and stop: each task of an array then builds its slice with "
                                     "--uids FILE --shard I/N, reading neither the annotations nor the path index.")
    license: str | None = setting(None, help="Comma-separated Objaverse licences to keep (e.g. by,by-sa,cc0).")
    up: Literal["auto", "y", "z"] = setting("auto", help="Up axis of mesh files (auto: y for glTF/GLB, z otherwise). "
                                                         "Objaverse is y-up.")
    download: bool = setting(False, help="Fetch --uids missing from an Objaverse root through the objaverse package.")
    how: HowItBuilds = nested(HowItBuilds)


@dataclass(frozen=True)
class Build3DFront:
    """build-3dfront."""

    front: Path = setting(None, required=True, exists=True, file_okay=False, help="Folder of 3D-FRONT house JSON files.")
    future: Path = setting(None, required=True, exists=True, file_okay=False,
                           help="The 3D-FUTURE-model folder (<jid>/raw_model.obj).")
    out: Path = setting(None, required=True, help=OUT_STORE)
    crops: FrontCrops = nested(FrontCrops)
    points: int = setting(PointParams.points, min=1, help="Points sampled per crop.")
    seed: int = setting(PointParams.seed, help="Seeds the crops and the sampling.")
    voxel_size: float | None = setting(PointParams.voxel_size, min=0, min_open=True,
                                       help="Open3D voxel down-sampling, in metres (after normalising).")
    objects_per_shard: int = setting(PointParams.objects_per_shard, min=1, help="Crops per zarr shard (one worker task).")
    shard: str | None = _shard("crops")
    how: HowItBuilds = nested(HowItBuilds)


@dataclass(frozen=True)
class BuildScenes:
    """build-scenes."""

    demos: Path = setting(None, required=True, exists=True, file_okay=False, help="A demos store written by collect-demos.")
    out: Path = setting(None, required=True, help=OUT_STORE)
    points: int = setting(PointParams.points, min=1, help="Points sampled per scene.")
    every: str = setting("keyframe", help="'keyframe': one sample per keyframe; N: every Nth camera frame.")
    seed: int = setting(PointParams.seed, help="Seeds the sampling.")
    workers: int = _workers()
    objects_per_shard: int = setting(PointParams.objects_per_shard, min=1, help="Scenes per zarr shard (one worker task).")
    shard: str | None = _shard("scenes")
    overwrite: bool = _overwrite()
    quiet: bool = _quiet()


@dataclass(frozen=True)
class CollectDemos:
    """collect-demos."""

    tasks: str = setting(None, required=True, help="Comma-separated RLBench task names, or 'all'.")
    out: Path = setting(None, required=True, help=OUT_STORE)
    params: DemoParams = nested(DemoParams)
    workers: int = _workers()
    shard: str | None = _shard("tasks x episodes")
    overwrite: bool = _overwrite()
    quiet: bool = _quiet()


@dataclass(frozen=True)
class ImportRLBench:
    """import-rlbench."""

    root: Path = setting(None, required=True, positional=True, exists=True, file_okay=False,
                         help="RLBench's data folder.")
    out: Path = setting(None, required=True, help="Output demos store (a folder).")
    tasks: str | None = setting(None, help="Comma-separated task folders to import [all under ROOT].")
    params: ImportParams = nested(ImportParams)
    workers: int = _workers()
    follow_symlinks: bool = setting(False, help="Read files that links in ROOT lead to outside it (by default such an "
                                                "episode is left out).")
    overwrite: bool = _overwrite()
    quiet: bool = _quiet()


@dataclass(frozen=True)
class Merge:
    """merge."""

    shards: tuple[str, ...] = setting(None, required=True, positional=True, help="The shards: paths or a quoted glob.")
    out: Path = setting(None, required=True, help="The merged store.")
    overwrite: bool = _overwrite()
    quiet: bool = _quiet()


@dataclass(frozen=True)
class RenderViews:
    """render-views."""

    points: str = setting(None, required=True, help="A point store: a folder, or a URL fsspec opens (s3://...).")
    out: Path = setting(None, required=True, help="Output views store (a folder).")
    params: ViewParams = nested(ViewParams)
    scenes: int | None = setting(None, min=1, help="Number of scenes (default: objects / M).")
    limit: int | None = setting(None, min=1, help="Render only the first N objects of the store.")
    shard: str | None = _shard("samples")
    how: HowItBuilds = nested(HowItBuilds)


@dataclass(frozen=True)
class HowItTrains:
    """How a training runs, not what it computes: none of these enters a run's settings hash (nor
    do TrainConfig's ckpt_every and log_every, marked how there)."""

    workers: int = _workers(2, "DataLoader workers")
    device: str = setting("cpu", how=True, help="cpu, cuda, cuda:1, ...")
    overwrite: bool = _overwrite()
    quiet: bool = _quiet()


@dataclass(frozen=True)
class TrainMae:
    """train mae."""

    views: str = setting(None, required=True, help="A views store from render-views; several as one: a glob "
                                                   "('data/views-*.zarr') or a comma list.")
    out: Path = setting(None, required=True, help="Run folder (checkpoints, logs, encoder.pt).")
    arch: Arch = setting(
        MaeParams.arch, help="Network whose encoder is pretrained: small (RVT's at a CPU size), rvt (RVT-1), 3dmvp "
                             "(the paper's: 8 encoder layers of 1024, patch 10).")
    masking: Masking = setting(MaeConfig.masking, help="Hide only the RGB of masked patches (the "
                                                                     "paper's best) or every channel.")
    mask_ratio: float = setting(MaeConfig.mask_ratio, min=0, max=1, min_open=True, max_open=True,
                                help="Share of each view's patches masked.")
    loss_on: LossOn = setting(MaeConfig.loss_on, help="Average the squared error over masked "
                                                                        "patches (MAE) or over every patch.")
    decoder_dim: int | None = setting(None, min=1, help="MAE decoder width [MaeConfig's; small: SMALL_DECODER's].")
    decoder_depth: int = setting(MaeConfig.decoder_depth, min=0, help="MAE decoder layers.")
    decoder_heads: int | None = setting(None, min=1, help="MAE decoder heads [MaeConfig's; small: SMALL_DECODER's].")
    epochs: float | None = setting(None, min=0, min_open=True, help="Passes over the training samples instead of "
                                                                    "--steps (the paper: 15).")
    # the pretraining's optimisation: TrainConfig's own defaults (no pretrained weights to scale)
    train: TrainConfig = nested(TrainConfig, hide=("pretrained_lr_scale",))
    val_fraction: float = setting(MaeParams.val_fraction, min=0, max=1, max_open=True,
                                  help="Share of objects held out (by uid) for validation.")
    how: HowItTrains = nested(HowItTrains)


@dataclass(frozen=True)
class TrainPolicy:
    """train policy."""

    demos: str = setting(None, required=True, help="A demos store from collect-demos; several as one: a glob "
                                                   "('data/demos-*.zarr') or a comma list.")
    out: Path = setting(None, required=True, help="Run folder (policy.pt, checkpoints, logs).")
    encoder: Path | None = setting(None, exists=True, help="Start the encoder from train mae's encoder.pt (or its run "
                                                           "folder): 3D-MVP. Else from scratch.")
    init_rvt: Path | None = setting(None, exists=True, dir_okay=False, help="Start every weight from an RVT checkpoint "
                                    "(RVT's model_*.pth or `mvpdata export rvt`'s file).")
    pretrained_proprio: bool = setting(False, help="With --encoder: load fc_bef_attn's proprio-half columns too, as "
                                                   "pretraining left them; by default they start fresh. docs/policy.md.")
    params: PolicyParams = nested(PolicyParams)
    epochs: float | None = setting(None, min=0, min_open=True, help="Passes over the samples instead of --steps.")
    snapshots: tuple[int, ...] = setting((), help="Comma-separated steps at which a policy file is also kept "
                                                  "(policy-<step>.pt), for learning curves.")
    # RVT's recipe (POLICY_TRAIN), the same defaults train_policy() takes; no validation pass
    train: TrainConfig = nested(TrainConfig, hide=("eval_every",), **POLICY_TRAIN)
    how: HowItTrains = nested(HowItTrains)


@dataclass(frozen=True)
class ExportLeRobot:
    """export lerobot."""

    demos: Path = setting(None, required=True, positional=True, exists=True, file_okay=False, help="A demos store.")
    out: Path = setting(None, required=True, help="The dataset folder to write.")
    params: ExportParams = nested(ExportParams)
    overwrite: bool = _overwrite()
    quiet: bool = _quiet()


@dataclass(frozen=True)
class ExportRVT:
    """export rvt."""

    source: Path = setting(None, required=True, positional=True, exists=True, help="A policy.pt or encoder.pt, or its run folder.")
    out: Path = setting(None, required=True, dir_okay=False, help="The .pth file to write.")
    pretrained_proprio: bool = setting(False, help="For an encoder: write fc_bef_attn's proprio-half columns as "
                                                   "pretraining left them (by default a fresh draw, as train policy "
                                                   "--encoder starts them).")
    seed: int = setting(TrainConfig.seed, help="For an encoder: the seed of the fresh proprio-half columns (train "
                                               "policy's --seed draws the same).")


@dataclass(frozen=True)
class Eval:
    """eval."""

    out: Path = setting(None, required=True, help="The evaluation folder (results.json, success.png).")
    policy: Path | None = setting(None, exists=True, help="train policy's policy.pt or its run folder.")
    expert: bool = setting(False, help="Evaluate the scripted experts instead (checks the harness).")
    tasks: str | None = setting(None, help="Comma-separated task names, or 'all'.")
    episodes_of: Path | None = setting(None, exists=True, help="Run the episodes of this demos store instead (their "
                                       "seeds, of the train split): does the policy reproduce what it was trained "
                                       "on? --tasks then selects among them.")
    params: EvalParams = nested(EvalParams)
    device: str = setting("cpu", how=True, help="cpu, cuda, cuda:1, ...")
    clip_weights: Path | None = setting(None, exists=True, dir_okay=False, help="For a policy trained with --text "
                                        "clip: its CLIP weights file, if no longer where training read it.")
    clip_vocab: Path | None = setting(None, exists=True, dir_okay=False, help="... and its BPE vocabulary.")
    workers: int = setting(1, min=1, how=True, help="Episodes run in this many processes (one thread each); the results do "
                                          "not depend on it.")
    batch: int = setting(1, min=1, max=64, help="A policy's episodes run this many at a time in lockstep, one forward "
                                                "for all (composes with --workers). A forward of B rows differs from "
                                                "one of 1 in the last bits, so B is part of the evaluation's identity; "
                                                "for a given B the results do not depend on --workers.")
    save_frames: int = setting(0, min=0, metavar="N", help="The first N episodes of each task keep the front camera "
                                                           "at each step: frames/<task>-<seed>.png (mvpdata browse "
                                                           "shows them).")
    overwrite: bool = _overwrite()
    quiet: bool = _quiet()


@dataclass(frozen=True)
class Preview:
    """preview."""

    store: Path = setting(None, required=True, positional=True, exists=True, help="A views, point or demos store.")
    out: Path = setting(None, required=True, help="PNG file to write.")
    index: int = setting(0, min=0, help="Sample (views store) or object (point store) index.")
    episode: int | None = setting(None, min=0, help="Demos store: the episode to show (cameras at each keyframe).")
    scale: int = setting(1, min=1, help="Enlarge each pixel this many times.")
    gif: Path | None = setting(None, help="Demos store: also write an animated GIF of the episode's camera frames here.")


@dataclass(frozen=True)
class ManifestShow:
    """manifest show."""

    path: str = setting(None, required=True, positional=True, help="A store or run folder.")
    json: bool = setting(False, help="Print the raw JSON.")


@dataclass(frozen=True)
class ManifestVerify:
    """manifest verify."""

    paths: tuple[str, ...] = setting(None, required=True, positional=True, help="Stores: paths or quoted globs.")
    against: Path | None = setting(None, exists=True, dir_okay=False, help="Also require the outputs to equal those "
                                   "of this (committed) manifest, e.g. manifests/*.json.")
    full: bool = setting(False, help="Rehash every block, whatever the store's verified stamp says (by default a "
                         "block whose files are unchanged since the last clean check is not read again).")


@dataclass(frozen=True)
class Run:
    """run."""

    pipeline_file: Path = setting(None, required=True, positional=True, help="A pipeline file (pipelines/*.toml).")
    variant: tuple[str, ...] = setting((), repeat=True, metavar="NAME[,NAME]", help="Apply the file's [variant.NAME] "
                                       "tables, in order (repeatable or comma-separated).")
    set: tuple[str, ...] = setting((), repeat=True, metavar="STAGE.OPTION=VALUE", help="Change or add one stage's "
                                   "option for this run (repeatable), e.g. --set policy.steps=2400.")
    reseed: tuple[str, ...] = setting((), repeat=True, metavar="STAGE=N[,STAGE=N]", help="Run stage STAGE with seed N "
                                      "(repeatable or comma-separated).")
    only: str | None = setting(None, help="Comma-separated stage names: run just these.")
    rebuild_changed: bool = setting(False, help="Rebuild outputs made with other settings or inputs (otherwise the "
                                                "run stops at them).")
    dry_run: bool = setting(False, help="Print each stage's resolved command and what changed it; run nothing.")
    reuse: bool = setting(True, help="A stage whose out does not exist yet takes up a finished output beside it "
                                     "that an earlier run made with the same settings from the same inputs under "
                                     "another name (--no-reuse: compute it again under its own).")
    record: Path | None = setting(None, dir_okay=False, help="After a successful run, write its record here "
                                  "(results/<study>/<row>/seed-<n>.json: the settings, the commit, the machine, the "
                                  "--measure stage's per-episode outcomes).")
    measure: str = setting("eval", help="With --record: the stage whose episodes it keeps.")
    also: str | None = setting(None, help="With --record: more stages (comma-separated) whose episodes it keeps.")


@dataclass(frozen=True)
class Study:
    """study."""

    study_file: Path = setting(None, required=True, positional=True, help="A study file (studies/*.toml).")
    rows: str | None = setting(None, help="Comma-separated row labels: only these.")
    seeds: str | None = setting(None, help="Seeds to run, e.g. 0,1 or 0-3: only these (declared ones).")
    print_commands: bool = setting(False, help="Print one `mvpdata run ... --record ...` line per row and seed (what "
                                               "a Slurm array runs) and stop.")
    dry_run: bool = setting(False, help="Resolve every run (its pipeline, variants, seeds) and say what is missing.")
    rebuild_changed: bool = setting(False, help="Rebuild outputs made with other settings (as run --rebuild-changed).")
    reuse: bool = setting(True, help="A stage whose out does not exist yet takes up a finished output beside it "
                                     "that an earlier run made with the same settings from the same inputs under "
                                     "another name (--no-reuse: compute it again under its own).")
    set: tuple[str, ...] = setting((), repeat=True, metavar="STAGE.OPTION=VALUE", help="How every run's stage runs "
                                   "(device, workers, quiet, log_every, ckpt_every; repeatable): what a run computes "
                                   "is the study's, so no other option may be set here.")
    results: Path = setting(Path("results"), file_okay=False, help="Where records go: RESULTS/<study>/<row>/seed-<n>.json.")


@dataclass(frozen=True)
class Report:
    """report."""

    study_file: Path = setting(None, required=True, positional=True, help="A study file (studies/*.toml).")
    results: Path = setting(Path("results"), file_okay=False, help="Where the study's records are.")
    png: Path | None = setting(None, file_okay=False, help="Also draw the study's figure here (<study>.png).")
    write_into: Path | None = setting(None, exists=True, dir_okay=False, help="Replace the study's block in this page "
                                      "(between its report markers) with the tables.")
    check: Path | None = setting(None, exists=True, dir_okay=False, help="Exit 1 unless this page's block equals the "
                                 "tables the records give.")


@dataclass(frozen=True)
class AnalyzeEvals:
    """analyze evals."""

    rows: tuple[str, ...] = setting(None, required=True, positional=True, metavar="NAME=EVAL_DIR[,EVAL_DIR...]...",
                                    help="Each row: a name and its eval folders (seeds), or globs of them.")
    perturbed: bool = setting(False, help="COLOSSEUM's factors from EVAL_DIR-<factor> beside each row's folder.")
    png: str | None = setting(None, help="Also draw the table as this PNG.")
    curves: str | None = setting(None, help="Rows are train policy run folders: draw their training losses here.")
    by_variation: bool = setting(False, help="Successes per task and variation.")
    demos: str | None = setting(None, help="With --by-variation: the training store, for its demonstrations per variation.")


@dataclass(frozen=True)
class AnalyzeProbe:
    """analyze probe."""

    policy: str = setting(None, required=True, positional=True, help="A policy.pt or its run folder.")
    demos: str = setting(None, required=True, positional=True, help="A demos store.")
    batch: int = setting(16, min=1, help="Samples a forward pass.")
    every: int = setting(1, min=1, help="Every k-th sample only.")
    switches: bool = setting(False, help="Only the samples whose target gripper state differs from the current one.")
    time: bool = setting(False, help="The grasp decision with the time input moved.")


@dataclass(frozen=True)
class AnalyzeGrips:
    """analyze grips."""

    folders: tuple[str, ...] = setting(None, required=True, positional=True, metavar="EXPERT_EVAL EVAL_DIR...",
                                       help="The expert's eval folder, then the policies'.")
    near_cm: float | None = setting(None, help="3 cm, 4 with --targets.")
    episodes: bool = setting(False, help="Every episode's first close against the grasp.")
    first_close: bool = setting(False, help="Each eval's episodes by the keyframe of their first close (no expert).")
    tracking: bool = setting(False, help="Does the policy's grasp follow the expert's? (needs --demos)")
    targets: bool = setting(False, help="First closes by the variation's target they lie nearest.")
    png: str | None = setting(None, help="With --tracking: the policies' grasps against the expert's.")
    demos: str | None = setting(None, metavar="STORE", help="With --tracking: the training demonstrations' store.")


@dataclass(frozen=True)
class AnalyzeKeyframeSteps:
    """analyze keyframe-steps."""

    demos: Path = setting(None, required=True, positional=True, help="A demos store.")
    image_size: int = setting(66, min=1, help="The virtual views' size the steps are measured in (Table 1's 66 px).")
    eval: tuple[Path, ...] = setting((), repeat=True, help="Eval folders (repeatable).")
    by_step: bool = setting(False, help="Each task's steps keyframe by keyframe.")


@dataclass(frozen=True)
class AnalyzeRuns:
    """analyze runs."""

    runs: tuple[Path, ...] = setting(None, required=True, positional=True, help="train policy run folders.")
    last: int = setting(200, min=1, help="Steps at the end to average over.")
    start: str | None = setting(None, help="fresh, or the encoder the run started from: how far its weights moved.")


@dataclass(frozen=True)
class AnalyzeVsExpert:
    """analyze vs-expert."""

    eval_dir: str = setting(None, required=True, positional=True, help="An eval folder.")
    demos: str = setting(None, required=True, positional=True, help="The demos store of the same episodes (the expert's).")
    episodes: int = setting(10, min=1, help="Episodes to compare.")
    choice_cm: float = setting(8.0, help="How far (cm) a keyframe may lie from the expert's and still count as its choice.")


@dataclass(frozen=True)
class Browse:
    """browse."""

    paths: tuple[str, ...] = setting(None, required=True, positional=True, help="Stores, run folders, eval folders "
                                     "and study files to show; a folder that is none of them is searched for them.")
    out: Path = setting(None, required=True, help="The site's folder (index.html and its pages).")
    sample: int = setting(6, min=0, help="Items of each input shown with pictures and 3D views (the first ones; a "
                                         "demos store's first episode of each task; an evaluation's saved rollouts, "
                                         "failures first).")
    overwrite: bool = _overwrite()
    quiet: bool = _quiet()


#: what a pipeline file's stage may name: the command's words -> its settings
COMMANDS = {"build-objaverse": BuildObjaverse, "build-3dfront": Build3DFront, "build-scenes": BuildScenes,
            "collect-demos": CollectDemos, "import-rlbench": ImportRLBench, "merge": Merge,
            "render-views": RenderViews, "train mae": TrainMae, "train policy": TrainPolicy,
            "export lerobot": ExportLeRobot, "export rvt": ExportRVT, "eval": Eval, "preview": Preview,
            "manifest show": ManifestShow, "manifest verify": ManifestVerify, "browse": Browse}


def how_of(command: str) -> frozenset[str]:
    """The options of a command (its words, as COMMANDS names it) that say how it runs, not what it
    computes (setting(..., how=True)): none for a word COMMANDS does not know."""
    cls = COMMANDS.get(command)
    return how_keys(cls) if cls is not None else frozenset()


#: every command's how options: what `study --set` may change
ALL_HOW = frozenset().union(*(how_keys(c) for c in COMMANDS.values()))
