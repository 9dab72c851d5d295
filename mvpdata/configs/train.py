"""The trainings' settings: TrainConfig (the optimisation, 3D-MVP's pretraining by default),
RVT_RECIPE (RVT-1's finetuning), MaeConfig and MaeParams (the masked autoencoder), PolicyParams
(what train policy takes beyond the optimiser)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal, get_args

from mvpdata import contract
from mvpdata.configs.fields import check_ranges, setting
from mvpdata.configs.models import Arch, RVTConfig, arch_config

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



Optimizer = Literal["adamw", "lamb"]
LrScale = Literal["absolute", "per_sample"]
CosineSpan = Literal["after_warmup", "total"]
#: auto: whichever a matmul measures faster on the run's device (train.flops.resolve_precision),
#: resolved before training; a run's identity records what it resolved to
Precision = Literal["fp32", "bf16", "auto"]

PRECISION_HELP = ("bf16: the forward pass under autocast (fast only where the CPU or GPU has bf16 units; not "
                  "bit-equal to fp32). auto: whichever a matmul measures faster here (docs/benchmarks.md).")


@dataclass(frozen=True)
class TrainConfig:
    """The optimisation, each setting once, nested whole into the training commands (train mae
    with these defaults: 3D-MVP's pretraining, AdamW, lr 1e-4, weight decay 0.01, batch 3; train
    policy with POLICY_TRAIN's: RVT-1's recipe). Warm-up then cosine, as RVT's."""

    steps: int | None = setting(1000, min=1, help="Optimiser steps [train policy: RVT's schedule, 15 epochs of "
                                                  "160,000 samples, i.e. 2,400,000 / --batch-size].")
    batch_size: int = setting(3, min=1, help="Samples a step (RVT: 3 a GPU).")
    lr: float = setting(1e-4, min=0, min_open=True, help="Learning rate (with --lr-scale per_sample, per sample: "
                                                         "times the batch size, as RVT).")
    min_lr: float = setting(1e-6, min=0, help="Where the cosine heads (per sample too with --lr-scale per_sample).")
    warmup: int = setting(100, min=0, help="Linear warm-up steps, then cosine decay.")
    weight_decay: float = setting(0.01, min=0, help="AdamW's weight decay (matrices only); with LAMB RVT's "
                                                    "lambda_weight_l2 (every parameter).")
    beta1: float = setting(0.9, min=0, max=1, max_open=True, option=False)
    beta2: float = setting(0.95, min=0, max=1, max_open=True, option=False)
    grad_clip: float = setting(1.0, min=0, help="Clip the gradient norm (0: never, as RVT).")
    optimizer: Optimizer = setting("adamw", help="AdamW, or RVT's LAMB.")
    lr_scale: LrScale = setting("absolute", help="absolute: --lr and --min-lr as they are; per_sample: times the "
                                                 "batch size (RVT's rule).")
    cosine_span: CosineSpan = setting(
        "after_warmup", help="after_warmup: the cosine reaches --min-lr on the last step; total: RVT's "
                             "CosineAnnealingLR with T_max = all steps, started after the warm-up (it stops short).")
    seed: int = setting(0, help="Seeds the initialisation, the masks (mae) or the augmentation (policy), and the "
                                "batch order.")
    eval_every: int = setting(100, min=1, help="Validation every this many steps.")
    eval_batches: int = setting(4, min=1, option=False)
    ckpt_every: int = setting(100, min=1, how=True, help="A checkpoint every this many steps.")
    log_every: int = setting(10, min=1, how=True, help="A log line every this many steps.")
    precision: Precision = setting("fp32", help=PRECISION_HELP)
    #: multiplies lr and min_lr for the parameters fit() is told are pretrained (a finetuned encoder's),
    #: so that they move more gently than the freshly drawn ones; 1: one rate for all
    pretrained_lr_scale: float = setting(
        1.0, min=0, min_open=True, flag="encoder-lr-scale",
        help="Multiply --lr and --min-lr by this for the pretrained weights (with --encoder or --init-rvt); 1: one "
             "rate for all, as RVT and the paper.")

    def __post_init__(self):
        check_ranges(self)  # every field's range and choice, as the command line checks them
        if self.min_lr > self.lr:
            raise ValueError(f"need --min-lr <= --lr (got lr {self.lr}, min_lr {self.min_lr})")

    def to_dict(self) -> dict:
        d = asdict(self)
        if d["pretrained_lr_scale"] == 1.0:  # runs made before the setting existed keep their identity
            del d["pretrained_lr_scale"]
        return d


#: train policy's defaults of TrainConfig: RVT's recipe, RVT's schedule (steps None: rvt_steps at
#: the run's global batch) and no validation pass (RVT's training has none). The command's
#: defaults and train_policy()'s are these, stated once.
POLICY_TRAIN = {**RVT_RECIPE, "steps": None, "eval_every": NO_VALIDATION}


def rvt_steps(batch_size: int, processes: int = 1) -> int:
    """RVT's number of optimiser steps at this batch size per process (rvt/train.py
    TRAINING_ITERATIONS x EPOCHS): 100,000 at RVT-1's 3 x 8 GPUs, 800,000 at batch 3 alone."""
    return RVT_EPOCHS * (RVT_TRAIN_ITER // (batch_size * processes))



def rvt_train_config(**overrides) -> TrainConfig:
    """TrainConfig with train policy's defaults (POLICY_TRAIN: RVT's recipe), fields replaced by
    overrides."""
    return TrainConfig(**{**POLICY_TRAIN, **overrides})


@dataclass(frozen=True)
class PolicyParams:
    """What train policy takes beyond the optimiser settings."""

    arch: Arch = setting(
        "rvt", help="Network when starting from scratch (mvpdata.configs.models.ARCHS): rvt (RVT-1), small (RVT's at a "
                    "CPU size), 3dmvp (the paper's).")
    image_size: int = setting(contract.IMAGE_SIZE, min=1, help="Virtual view size in pixels.")
    patch_size: int | None = setting(None, min=1, help="Patch size in pixels when starting from scratch [the arch's: "
                                                       "11, RVT's at 220 px]; must divide --image-size.")
    augment: bool = setting(True, help="RVT's SE(3) augmentation of cloud and action.")
    aug_translation: float | tuple[float, float, float] = setting(
        0.125, min=0, metavar="S|X,Y,Z", help="SE(3) augmentation: largest shift, as a share of the bounds' extent, "
                                             "on every axis or per axis x,y,z (RVT's transform_augmentation_xyz: "
                                             "0.125 on each).")
    aug_yaw: float = setting(45.0, min=0, max=180, help="SE(3) augmentation: largest yaw in degrees "
                                                        "(RVT's transform_augmentation_rpy: 45).")
    img_aug: float = setting(IMG_AUG, help="RVT's image noise: its largest amplitude (0: none).")
    text: contract.TextEncoder = setting(
        "hashed", help="Instruction embeddings for RVT's (77, 512) language slot: hashed words (offline), context "
                       "(the hashed words with the sentence at every token, as CLIP's outputs have it; offline), "
                       "lexicon (context whose colour words carry their RGB; offline), or clip (RVT's: CLIP RN50's "
                       "text transformer on --clip-weights). docs/policy.md.")
    clip_weights: str | None = setting(None, help="CLIP's weights file (OpenAI's RN50.pt, or a state_dict file); "
                                                  "implies --text clip.")
    clip_vocab: str | None = setting(None, help="CLIP's BPE vocabulary (bpe_simple_vocab_16e6.txt.gz) "
                                                "[beside --clip-weights].")
    time_input: bool = setting(True, flag="time", help="Feed RVT's proprioception time; --no-time holds it at 0 in "
                                                       "training and eval, so that the policy cannot read the "
                                                       "keyframe index (an ablation). docs/policy.md.")

    def network(self) -> RVTConfig:
        """The network these settings build from scratch: RVT's named size `arch` (ARCHS) at
        image_size, with patch_size if given. The other sizes are the arch's, never restated here."""
        return arch_config(self.arch, img_size=self.image_size,
                           **({} if self.patch_size is None else {"img_patch_size": self.patch_size}))

    def __post_init__(self):
        check_ranges(self)


#: what the MAE hides of a masked patch: its RGB only (the paper's best) or every channel
Masking = Literal["rgb", "all"]
MASKINGS: tuple[str, ...] = get_args(Masking)
#: where the MAE's squared error is averaged: the masked patches (MAE's) or every patch
LossOn = Literal["masked", "all"]


@dataclass(frozen=True)
class MaeConfig:
    masking: Masking = setting("rgb", help="Hide only the RGB of masked patches (the paper's best) or every channel.")
    mask_ratio: float = setting(0.75, min=0, max=1, min_open=True, max_open=True,
                                help="Share of each view's patches masked.")
    decoder_dim: int = setting(512, min=1, help="MAE decoder width.")
    decoder_depth: int = setting(2, min=0, help="MAE decoder layers.")
    decoder_heads: int = setting(8, min=1, help="MAE decoder heads.")
    loss_on: LossOn = setting("masked", help="Average the squared error over masked patches (MAE) or over every "
                                             "patch.")

    def __post_init__(self):
        check_ranges(self)  # every field's range and choice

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

    arch: str = "small"  # mvpdata.configs.models.ARCHS
    mae: MaeConfig = MaeConfig()
    val_fraction: float = 0.02
