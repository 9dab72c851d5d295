"""3D-MVP's masked autoencoder around the encoder E of RVT's network (mvpdata.models.rvt).

Per sample and per view, a fraction `mask_ratio` of the view's patches is masked (MAE: argsort
uniform noise, the same number in every view). Two strategies, as the paper compares them:

* "rgb": only the RGB channels of masked patches are hidden; depth, xyz and the location channels
  stay visible; the decoder reconstructs RGB.
* "all": every channel of masked patches is hidden; the decoder reconstructs the seven varying
  channels (xyz, RGB, depth; the location channels are constants).

Hidden channels are set to 0 in the input image, before RVT's first convolution, and a learned
mask token is added to the tokens of masked patches. Masking at the input, rather than dropping
tokens as MAE does, is what keeps the encoder exactly RVT's: RVT normalises each view's patch grid
with GroupNorm, whose statistics span every patch, so a dropped token's content would still reach
the visible ones; with the content zeroed nothing of it does. The price: the encoder processes
every token (no 4x saving under "all").

The decoder is a light transformer over all V x N tokens (3D-MVP: 2 layers, 8 heads), built of
RVT's layer type; the loss is the per-pixel squared error, averaged over the masked patches
(loss_on="masked", MAE's choice) or over every patch ("all", the paper's formula read literally).
"""

from __future__ import annotations

import torch
from torch import nn

from mvpdata import contract
from mvpdata.configs.models import RVTConfig
from mvpdata.configs.train import MaeConfig
from mvpdata.models.rvt import Attention, FeedForward, PreNorm, RVTEncoder

#: Channels each strategy reconstructs.
TARGET_CHANNELS = {"rgb": (3, 4, 5), "all": (0, 1, 2, 3, 4, 5, 6)}


def patchify(x: torch.Tensor, p: int) -> torch.Tensor:
    """(B, V, C, H, W) -> (B, V, N, p * p * C), patches row-major, as the encoder orders its tokens."""
    b, v, c, h, w = x.shape
    x = x.reshape(b, v, c, h // p, p, w // p, p).permute(0, 1, 3, 5, 4, 6, 2)
    return x.reshape(b, v, (h // p) * (w // p), p * p * c)


def unpatchify(x: torch.Tensor, p: int, c: int) -> torch.Tensor:
    """Inverse of patchify: (B, V, N, p * p * c) -> (B, V, c, H, W)."""
    b, v, n, _ = x.shape
    g = int(round(n ** 0.5))
    x = x.reshape(b, v, g, g, p, p, c).permute(0, 1, 6, 2, 4, 3, 5)
    return x.reshape(b, v, c, g * p, g * p)


def random_masking(b: int, v: int, n: int, ratio: float, *, generator: torch.Generator | None = None,
                   device=None, noise: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """MAE's per-view random masking: (keep (B, V, n_keep) int64 token indices in increasing order,
    mask (B, V, n) bool, True where masked). n_keep = round(n * (1 - ratio)), at least 1. The
    lowest-noise tokens are kept: noise (B, V, n) if given, else drawn from generator."""
    n_keep = max(1, int(round(n * (1.0 - ratio))))
    if noise is None:
        noise = torch.rand(b, v, n, generator=generator, device=generator.device if generator is not None else device)
    keep = noise.argsort(dim=-1)[..., :n_keep].sort(dim=-1).values.to(device)
    mask = torch.ones(b, v, n, dtype=torch.bool, device=device)
    mask.scatter_(-1, keep, False)
    return keep, mask


class MVTMAE(nn.Module):
    """Masked autoencoder: encoder (RVTEncoder) + light decoder. forward(views) -> dict with
    loss (scalar), pred (B, V, N, p * p * c), mask (B, V, N) and target (B, V, N, p * p * c)."""

    def __init__(self, encoder_cfg: RVTConfig = RVTConfig(), cfg: MaeConfig = MaeConfig()):
        super().__init__()
        self.cfg = cfg
        self.encoder = RVTEncoder(encoder_cfg)
        e = encoder_cfg
        self.targets = TARGET_CHANNELS[cfg.masking]
        self.hidden = contract.CH_RGB if cfg.masking == "rgb" else slice(0, contract.NUM_CHANNELS)
        self.mask_token = nn.Parameter(torch.zeros(2 * e.im_channels))  # added to masked patches' tokens
        self.dec_embed = nn.Linear(e.attn_dim, cfg.decoder_dim)
        self.dec_pos = nn.Parameter(torch.zeros(1, e.num_img * e.grid * e.grid, cfg.decoder_dim))
        heads = cfg.decoder_heads
        self.dec_layers = nn.ModuleList(
            nn.ModuleList([PreNorm(cfg.decoder_dim, Attention(cfg.decoder_dim, heads, cfg.decoder_dim // heads, 0.0)),
                           PreNorm(cfg.decoder_dim, FeedForward(cfg.decoder_dim))])
            for _ in range(cfg.decoder_depth))
        self.dec_norm = nn.LayerNorm(cfg.decoder_dim)
        self.head = nn.Linear(cfg.decoder_dim, e.img_patch_size ** 2 * len(self.targets))
        for p in (self.mask_token, self.dec_pos):
            nn.init.trunc_normal_(p, std=0.02)

    def masked_input(self, views: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """The views as the encoder sees them: the hidden channels of masked patches set to 0."""
        e = self.encoder.cfg
        b, v = views.shape[:2]
        p, g = e.img_patch_size, e.grid
        hidden = mask.view(b, v, 1, g, 1, g, 1).expand(-1, -1, -1, -1, p, -1, p).reshape(b, v, 1, g * p, g * p)
        out = views.clone()
        out[:, :, self.hidden] = views[:, :, self.hidden].masked_fill(hidden, 0.0)
        return out

    def forward(self, views: torch.Tensor, *, generator: torch.Generator | None = None,
                noise: torch.Tensor | None = None) -> dict:
        """noise (B, V, N), if given, decides the masks (per sample: train mae draws each sample's
        from its position in the step's batch, so that any number of processes masks alike)."""
        e, cfg = self.encoder.cfg, self.cfg
        b, v = views.shape[:2]
        n = e.grid * e.grid
        _, mask = random_masking(b, v, n, cfg.mask_ratio, generator=generator, device=views.device, noise=noise)
        extra = mask.reshape(b, v * n, 1).to(views.dtype) * self.mask_token
        y = self.dec_embed(self.encoder.encode(self.masked_input(views, mask), extra)) + self.dec_pos
        for attn, ff in self.dec_layers:
            y = attn(y) + y
            y = ff(y) + y
        pred = self.head(self.dec_norm(y)).view(b, v, n, -1)
        target = patchify(views[:, :, list(self.targets)], e.img_patch_size)
        err = ((pred - target) ** 2).mean(dim=-1)  # (B, V, N): per-pixel squared error, per patch
        if cfg.loss_on == "masked":
            loss = (err * mask).sum() / mask.sum()
        else:
            loss = err.mean()
        return {"loss": loss, "pred": pred, "mask": mask, "target": target}

    def reconstruct(self, views: torch.Tensor, out: dict) -> torch.Tensor:
        """(B, V, c, H, W) of the target channels: visible patches as given, masked ones predicted."""
        p = self.encoder.cfg.img_patch_size
        mixed = torch.where(out["mask"][..., None], out["pred"], out["target"])
        return unpatchify(mixed, p, len(self.targets))
