"""The sizes of RVT's network (RVTConfig) and its named sizes (ARCHS): settings, not modules, so
that the command line and the policy's settings read them without torch (mvpdata.models.rvt builds
the network from one)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Literal

from mvpdata import contract


@dataclass(frozen=True)
class RVTConfig:
    """Sizes of the network. Defaults: RVT-1 (rvt/mvt/config.py)."""

    depth: int = 8
    img_size: int = contract.IMAGE_SIZE
    num_img: int = len(contract.VIEWS)
    proprio_dim: int = 4
    lang_dim: int = 512
    lang_len: int = 77
    img_feat_dim: int = 3  # RGB; + 3 correspondence + 1 depth + 3 pixel location = 10 input channels
    feat_dim: int = 72 * 3 + 2 + 2
    im_channels: int = 64
    attn_dim: int = 512
    attn_heads: int = 8
    attn_dim_head: int = 64
    attn_dropout: float = 0.1
    img_patch_size: int = 11
    final_dim: int = 64
    #: attention layers [0, within_layers) attend within each view; the rest over all views
    within_layers: int | None = None  # None: depth // 2 (RVT)
    #: language tokens join before this layer (must be >= within_layers); None: within_layers (RVT)
    lang_layer: int | None = None

    def __post_init__(self):
        if self.img_size // self.img_patch_size < 1:
            raise ValueError(f"image size {self.img_size} is smaller than the patch {self.img_patch_size}")
        if self.img_size % self.img_patch_size:
            raise ValueError(f"image size {self.img_size} is not a multiple of the patch size {self.img_patch_size}")
        if self.final_dim != self.im_channels:
            raise ValueError("final_dim must equal im_channels (RVT's final layer feeds trans_decoder)")
        if self.im_channels % 4 or (2 * self.im_channels) % 4:
            raise ValueError("im_channels must be a multiple of 4 (GroupNorm(4))")
        if not 0 <= self.within <= self.depth or not self.within <= self.lang_at <= self.depth:
            raise ValueError(f"need 0 <= within_layers <= lang_layer <= depth (got {self.within}, {self.lang_at}, "
                             f"{self.depth})")

    @property
    def within(self) -> int:
        return self.depth // 2 if self.within_layers is None else self.within_layers

    @property
    def lang_at(self) -> int:
        return self.within if self.lang_layer is None else self.lang_layer

    @property
    def grid(self) -> int:
        return self.img_size // self.img_patch_size

    @property
    def in_channels(self) -> int:
        return self.img_feat_dim + 3 + 3 + 1

    def to_dict(self) -> dict:
        return asdict(self)



#: Named sizes. "rvt": RVT-1 exactly (36.3M parameters). "small": the same architecture at a CPU
#: size (4 layers of 128, 32 image channels, no attention dropout, which costs 5x on CPU).
#: "3dmvp": the paper's encoder (8 layers, 8 heads, hidden 1024, patch 10) followed by a 2-layer
#: decoder with language, and RVT's heads.
Arch = Literal["rvt", "small", "3dmvp"]  # ARCHS' names (a test holds them equal)
ARCHS: dict[str, RVTConfig] = {
    "rvt": RVTConfig(),
    "small": RVTConfig(depth=4, im_channels=32, final_dim=32, attn_dim=128, attn_heads=4, attn_dim_head=32,
                       attn_dropout=0.0),
    "3dmvp": RVTConfig(depth=10, img_patch_size=10, attn_dim=1024, attn_heads=8, attn_dim_head=128,
                       within_layers=4, lang_layer=8),
}



def arch_config(arch: str, **overrides) -> RVTConfig:
    """A named size (ARCHS) with fields replaced, e.g. arch_config("small", img_size=110)."""
    if arch not in ARCHS:
        raise ValueError(f"unknown architecture {arch!r} (choose from {', '.join(ARCHS)})")
    return replace(ARCHS[arch], **overrides)
