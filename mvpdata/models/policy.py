"""An RVT-style manipulation policy: the MVT encoder (pretrainable by train mae) plus a light action
decoder, as 3D-MVP splits RVT's multi-view transformer.

Decoder D: the instruction's tokens (a learned word embedding: RVT's CLIP weights cannot be
fetched offline) and the proprioception (gripper open, two finger joints, time), then
`depth` attention layers over language + every view's tokens. Heads:
  * translation: each view's tokens -> a patch x patch block of heatmap logits (a linear map and a
    pixel shuffle), so a view gives an S x S heatmap;
  * rotation (3 x 72 Euler bins), gripper open (2), ignore collisions (2): from the max over all
    tokens concatenated with each view's heatmap-weighted mean token.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import asdict, dataclass

import torch
from torch import nn

from mvpdata.actions import ROT_BINS
from mvpdata.models.mvt import Block, MVTConfig, MVTEncoder, _init_weights


@dataclass(frozen=True)
class PolicyConfig:
    depth: int = 2
    heads: int = 8  # train policy: 0 for as many as the encoder has
    vocab: int = 4096
    max_words: int = 32
    proprio_dim: int = 4
    rot_bins: int = ROT_BINS
    dropout: float = 0.1

    def to_dict(self) -> dict:
        return asdict(self)


def tokenize(instructions: list[str], vocab: int = 4096, max_words: int = 32) -> torch.Tensor:
    """(B, max_words) int64 word ids: lower-case words hashed (crc32) into 1..vocab-1, 0 for padding."""
    out = torch.zeros(len(instructions), max_words, dtype=torch.int64)
    for i, text in enumerate(instructions):
        words = re.findall(r"[a-z0-9]+", text.lower())[:max_words]
        for j, w in enumerate(words):
            out[i, j] = 1 + zlib.crc32(w.encode()) % (vocab - 1)
    return out


class RVTPolicy(nn.Module):
    """forward(views (B, V, 10, S, S), proprio (B, 4), words (B, L)) -> dict of logits:
    heatmap (B, V, S, S), rot (B, 3, bins), grip (B, 2), collide (B, 2)."""

    def __init__(self, encoder_cfg: MVTConfig = MVTConfig(), cfg: PolicyConfig = PolicyConfig()):
        super().__init__()
        self.cfg = cfg
        self.encoder = MVTEncoder(encoder_cfg)
        d = encoder_cfg.dim
        p = encoder_cfg.patch
        self.words = nn.Embedding(cfg.vocab, d, padding_idx=0)
        self.lang_pos = nn.Parameter(torch.zeros(1, cfg.max_words, d))
        self.proprio = nn.Linear(cfg.proprio_dim, d)
        self.blocks = nn.ModuleList(Block(d, cfg.heads, 4, cfg.dropout) for _ in range(cfg.depth))
        self.norm = nn.LayerNorm(d)
        self.heat = nn.Linear(d, p * p)
        self.feat = nn.Sequential(nn.Linear(d * (1 + encoder_cfg.views), d), nn.GELU(),
                                  nn.Linear(d, 3 * cfg.rot_bins + 4))
        nn.init.trunc_normal_(self.lang_pos, std=0.02)
        for m in (self.proprio, self.blocks, self.norm, self.heat, self.feat):
            m.apply(_init_weights)

    def forward(self, views: torch.Tensor, proprio: torch.Tensor, words: torch.Tensor) -> dict:
        e = self.encoder.cfg
        b, v = views.shape[:2]
        z = self.encoder(views)  # (B, V, N, D)
        n, d = z.shape[2], z.shape[3]
        z = z + self.proprio(proprio)[:, None, None, :]
        lang = self.words(words) + self.lang_pos[:, :words.shape[1]]
        x = torch.cat([lang, z.reshape(b, v * n, d)], dim=1)
        for block in self.blocks:
            x = block(x)
        x = self.norm(x)
        tok = x[:, words.shape[1]:].reshape(b, v, n, d)
        g, p = e.grid, e.patch
        heat = self.heat(tok).view(b, v, g, g, p, p).permute(0, 1, 2, 4, 3, 5).reshape(b, v, g * p, g * p)
        # each view's tokens weighted by its heatmap, pooled to the token grid
        w = torch.softmax(heat.reshape(b, v, -1), dim=-1).view(b, v, g, p, g, p).sum(dim=(3, 5)).reshape(b, v, n)
        pooled = torch.einsum("bvn,bvnd->bvd", w, tok).reshape(b, v * d)
        f = self.feat(torch.cat([tok.amax(dim=(1, 2)), pooled], dim=-1))
        k = self.cfg.rot_bins
        return {"heatmap": heat, "rot": f[:, :3 * k].view(b, 3, k), "grip": f[:, 3 * k:3 * k + 2],
                "collide": f[:, 3 * k + 2:]}
