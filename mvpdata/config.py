"""Every training's settings in one place, as dataclasses, with nothing heavier than the contract
imported, so that the command line reads its defaults here (one source for each default):
the stages' settings (PointParams, ViewParams, DemoParams, ImportParams, ExportParams: each
"everything that decides an output's bytes"), TrainConfig (the optimisation, 3D-MVP's
pretraining by default), RVT_RECIPE (RVT-1's finetuning), MaeConfig and MaeParams (the masked
autoencoder), PolicyParams (what train policy takes beyond the optimiser), and the identity a run
records of them. Each stage module imports its own from here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from mvpdata import contract

#: RVT-1's optimisation (rvt/configs/rvt.yaml over rvt/config.py, rvt/train.py, models/rvt_agent.py):
#: LAMB, lr 1e-4 per sample (times batch size x GPUs), 2000 warm-up steps, cosine with T_max = all
#: steps down towards lr / 100, lambda_weight_l2 1e-6 on every parameter, no gradient clipping,
#: betas (0.9, 0.999), batch 3 per GPU.
RVT_RECIPE = dict(optimizer="lamb", lr=1e-4, min_lr=1e-6, lr_scale="per_sample", warmup=2000, cosine_span="total",
                  weight_decay=1e-6, beta1=0.9, beta2=0.999, grad_clip=0.0, batch_size=3)
#: RVT's schedule (rvt/configs/rvt.yaml epochs, rvt/config.py train_iter): 15 "epochs" of 160,000
#: samples each, whatever the data set's size.
RVT_EPOCHS, RVT_TRAIN_ITER = 15, 16 * 10000
#: train policy runs no validation pass (RVT's training has none): its eval_every
NO_VALIDATION = 10 ** 9
#: RVT's rvt.img_aug: the largest image noise.
IMG_AUG = 0.1


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings. Defaults: 3D-MVP's pretraining (AdamW, lr 1e-4, weight decay 0.01,
    batch 3); warm-up and decay as RVT's (warm-up then cosine)."""

    steps: int = 1000
    batch_size: int = 3
    lr: float = 1e-4
    min_lr: float = 1e-6
    warmup: int = 100
    weight_decay: float = 0.01
    beta1: float = 0.9
    beta2: float = 0.95
    grad_clip: float = 1.0
    optimizer: str = "adamw"  # or "lamb" (RVT)
    #: "absolute", or "per_sample": lr and min_lr are multiplied by the batch size (RVT's rule)
    lr_scale: str = "absolute"
    #: the cosine's period: "after_warmup" (ends at min_lr on the last step) or "total" (RVT:
    #: CosineAnnealingLR with T_max = all steps, started after the warm-up)
    cosine_span: str = "after_warmup"
    seed: int = 0
    eval_every: int = 100
    eval_batches: int = 4
    ckpt_every: int = 100
    log_every: int = 10
    precision: str = "fp32"  # or "bf16": the loss under torch.autocast (AMX on recent Xeons, tensor cores on GPUs)
    #: multiplies lr and min_lr for the parameters fit() is told are pretrained (a finetuned encoder's),
    #: so that they move more gently than the freshly drawn ones; 1: one rate for all
    pretrained_lr_scale: float = 1.0

    def __post_init__(self):
        for name in ("steps", "batch_size", "eval_every", "ckpt_every", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1 (got {getattr(self, name)})")
        if self.optimizer not in ("adamw", "lamb"):
            raise ValueError(f"optimizer {self.optimizer!r}: choose adamw or lamb")
        if self.lr_scale not in ("absolute", "per_sample"):
            raise ValueError(f"lr_scale {self.lr_scale!r}: choose absolute or per_sample")
        if self.cosine_span not in ("after_warmup", "total"):
            raise ValueError(f"cosine_span {self.cosine_span!r}: choose after_warmup or total")
        if self.warmup < 0 or self.grad_clip < 0 or self.weight_decay < 0:
            raise ValueError("warmup, grad_clip and weight_decay must not be negative")
        if self.precision not in ("fp32", "bf16"):
            raise ValueError(f"precision {self.precision!r}: choose fp32 or bf16")
        if self.lr <= 0 or self.min_lr < 0 or self.min_lr > self.lr:
            raise ValueError(f"need 0 <= min_lr <= lr and lr > 0 (got lr {self.lr}, min_lr {self.min_lr})")
        if not self.pretrained_lr_scale > 0:
            raise ValueError(f"pretrained_lr_scale must be positive (got {self.pretrained_lr_scale})")

    def to_dict(self) -> dict:
        d = asdict(self)
        if d["pretrained_lr_scale"] == 1.0:  # runs made before the setting existed keep their identity
            del d["pretrained_lr_scale"]
        return d


def rvt_steps(batch_size: int, processes: int = 1) -> int:
    """RVT's number of optimiser steps at this batch size per process (rvt/train.py
    TRAINING_ITERATIONS x EPOCHS): 100,000 at RVT-1's 3 x 8 GPUs, 800,000 at batch 3 alone."""
    return RVT_EPOCHS * (RVT_TRAIN_ITER // (batch_size * processes))


def rvt_train_config(**overrides) -> TrainConfig:
    """TrainConfig with RVT's recipe (RVT_RECIPE), fields replaced by overrides."""
    return TrainConfig(**{**RVT_RECIPE, **overrides})


@dataclass(frozen=True)
class PolicyParams:
    """What train policy takes beyond the optimiser settings."""

    arch: str = "rvt"  # mvpdata.models.rvt.ARCHS, when starting from scratch
    image_size: int = contract.IMAGE_SIZE
    patch_size: int | None = None  # the network's patch, when starting from scratch; None: the arch's (RVT: 11)
    augment: bool = True  # RVT's SE(3) augmentation
    # RVT's transform_augmentation_xyz: the largest shift, as a share of the bounds' extent, on every
    # axis (a float) or per axis (x, y, z)
    aug_translation: float | tuple[float, float, float] = 0.125
    aug_yaw: float = 45.0  # RVT's transform_augmentation_rpy (yaw), degrees
    img_aug: float = IMG_AUG
    text: str = "hashed"  # or "clip" (RVT's): CLIP's text transformer on clip_weights
    clip_weights: str | None = None
    clip_vocab: str | None = None
    time_input: bool = True  # RVT's proprioception time; False holds it at 0 (an ablation, docs/policy.md)


MASKINGS = ("rgb", "all")


@dataclass(frozen=True)
class MaeConfig:
    masking: str = "rgb"
    mask_ratio: float = 0.75
    decoder_dim: int = 512
    decoder_depth: int = 2
    decoder_heads: int = 8
    loss_on: str = "masked"

    def __post_init__(self):
        if self.masking not in MASKINGS:
            raise ValueError(f"unknown masking {self.masking!r} (choose from {', '.join(MASKINGS)})")
        if not 0.0 < self.mask_ratio < 1.0:
            raise ValueError(f"mask ratio {self.mask_ratio} must lie strictly between 0 and 1")
        if self.loss_on not in ("masked", "all"):
            raise ValueError(f"loss_on {self.loss_on!r}: choose masked or all")

    def to_dict(self) -> dict:
        return asdict(self)


#: the decoder of the small encoder (a CPU size); MaeConfig's own defaults are the paper's
SMALL_DECODER = {"decoder_dim": 128, "decoder_heads": 4}


def mae_config(arch: str, **settings) -> MaeConfig:
    """MaeConfig for an encoder arch: settings given as None take the arch's decoder (the small
    arch's SMALL_DECODER, else MaeConfig's defaults)."""
    base = SMALL_DECODER if arch == "small" else {}
    return MaeConfig(**{**base, **{k: v for k, v in settings.items() if v is not None}})


@dataclass(frozen=True)
class MaeParams:
    """What train mae takes beyond the optimiser settings (TrainConfig)."""

    arch: str = "small"  # mvpdata.models.rvt.ARCHS
    mae: MaeConfig = MaeConfig()
    val_fraction: float = 0.02


def _check_counts(obj, *, at_least_one: tuple[str, ...] = (), not_negative: tuple[str, ...] = ()) -> None:
    """The options' range checks every stage's settings share, named as the command line names them."""
    for name in at_least_one:
        if getattr(obj, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be at least 1 (got {getattr(obj, name)})")
    for name in not_negative:
        if getattr(obj, name) < 0:
            raise ValueError(f"--{name.replace('_', '-')} must not be negative (got {getattr(obj, name)})")



# --- the stages' settings ----------------------------------------------------------------------

@dataclass(frozen=True)
class PointParams:
    """Everything that decides a point store's bytes (written to the manifest)."""

    points: int = 20000
    seed: int = 0
    fill: float = 0.8
    random_yaw: bool = False
    scale_jitter: float = 0.0
    voxel_size: float | None = None
    min_faces: int = 2
    max_faces: int = 2_000_000
    require_texture: bool = False
    objects_per_shard: int = 32

    def __post_init__(self):
        for name in ("points", "objects_per_shard", "min_faces", "max_faces"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be at least 1 (got {getattr(self, name)})")
        if not 0 < self.fill <= 1:
            raise ValueError(f"--fill must lie in (0, 1] (got {self.fill})")
        if not 0 <= self.scale_jitter < 1:
            raise ValueError(f"--scale-jitter must lie in [0, 1) (got {self.scale_jitter})")
        if self.voxel_size is not None and self.voxel_size <= 0:
            raise ValueError(f"--voxel-size must be positive (got {self.voxel_size})")
        if self.min_faces > self.max_faces:
            raise ValueError(f"--min-faces {self.min_faces} exceeds --max-faces {self.max_faces}")


@dataclass(frozen=True)
class ViewParams:
    """Everything that decides a views store's bytes."""

    image_size: int = contract.IMAGE_SIZE
    views: tuple[str, ...] = contract.VIEWS
    renders: int = 1
    seed: int = 0
    objects_per_scene: int = 1
    yaw: bool = True
    scale_min: float = 0.75
    scale_max: float = 1.0
    table_points: int = 20000
    xyz_mode: str = "depth"
    samples_per_shard: int = 16
    keep_pose: bool = False

    def __post_init__(self):
        _check_counts(self, at_least_one=("image_size", "renders", "objects_per_scene", "samples_per_shard"),
                      not_negative=("table_points",))
        if not self.views or len(set(self.views)) != len(self.views):
            raise ValueError(f"--views {','.join(self.views)}: give each view once")
        unknown = [v for v in self.views if v not in contract.VIEW_AXES]
        if unknown:  # an error now, before any work
            raise ValueError(f"--views: unknown view(s) {unknown}; known: {contract.VIEWS}")
        if not 0 < self.scale_min <= self.scale_max:
            raise ValueError(f"need 0 < --scale-min <= --scale-max (got {self.scale_min}, {self.scale_max})")
        if self.xyz_mode not in ("depth", "composite"):
            raise ValueError(f"--xyz {self.xyz_mode!r}: choose depth or composite")


@dataclass(frozen=True)
class DemoParams:
    """Everything that decides a demos store's bytes."""

    episodes: int = 20
    seed: int = 0
    split: str = "train"
    camera_every: int = 10
    max_retries: int = 5
    image_size: int = 128
    robot_visuals: str = "lowpoly"
    perturb: str | None = None  # a COLOSSEUM factor, or all_mixed (mvpdata.sim.perturb)
    detours: int = 0  # the expert's extra waypoints before its first action: 0 to this many (run_episode)

    def __post_init__(self):
        _check_counts(self, at_least_one=("episodes", "camera_every", "image_size"),
                      not_negative=("detours", "max_retries"))
        if self.split not in contract.SPLITS:
            raise ValueError(f"--split {self.split!r}: choose {', '.join(contract.SPLITS)}")


@dataclass(frozen=True)
class ImportParams:
    """Everything besides the files that decides the store's bytes."""

    cameras: tuple[str, ...] = contract.DEMO_CAMERAS
    camera_every: int = 1  # RLBench records the cameras at every frame; keep every n-th (and the keyframes)
    seed: int = 0  # picks each episode's instruction among its variation's descriptions

    def __post_init__(self):
        if self.camera_every < 1:
            raise ValueError(f"--camera-every must be at least 1 (got {self.camera_every})")
        if not self.cameras:
            raise ValueError("--cameras: name at least one camera")
        bad = [c for c in self.cameras if c not in contract.RLBENCH_CAMERAS]
        if bad:
            raise ValueError(f"--cameras {', '.join(bad)}: RLBench's cameras are {', '.join(contract.RLBENCH_CAMERAS)}")
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError("--cameras names a camera more than once")


#: LeRobot's codec names (video_utils VALID_VIDEO_CODECS) -> the encoder PyAV opens.
CODECS = {"libsvtav1": "libsvtav1", "h264": "libx264"}
#: the canonical names get_video_info records
CANONICAL = {"libsvtav1": "av1", "h264": "h264"}


@dataclass(frozen=True)
class ExportParams:
    fps: int = 10
    cameras: tuple[str, ...] | None = None  # None: all of the store's
    episodes: tuple[int, ...] | None = None  # store episode indices; None: every successful one
    vcodec: str = "libsvtav1"  # LeRobot's default
    crf: int = 30  # LeRobot's default
    robot_type: str = "panda"

    def __post_init__(self):
        if self.fps < 1:
            raise ValueError(f"--fps must be at least 1 (got {self.fps})")
        if self.vcodec not in CODECS:
            raise ValueError(f"--vcodec {self.vcodec!r}: choose {' or '.join(CODECS)}")
        for name, values in (("cameras", self.cameras), ("episodes", self.episodes)):
            if values is not None:
                twice = sorted({v for v in values if list(values).count(v) > 1}, key=str)
                if twice:
                    raise ValueError(f"--{name} names {', '.join(map(str, twice))} more than once")
                if not values:
                    raise ValueError(f"--{name}: name at least one")
        if self.episodes is not None and any(isinstance(e, bool) or not isinstance(e, int) or e < 0
                                             for e in self.episodes):
            raise ValueError(f"--episodes: store episode indices are whole numbers from 0 (got {list(self.episodes)})")
