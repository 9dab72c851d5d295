"""RVT-1's multi-view transformer (NVlabs/RVT `rvt/mvt/mvt_single.py` with the defaults of
`rvt/mvt/config.py`), module for module, written from reading that code.

Every submodule has RVT's attribute name, so `RVTMVT.state_dict()` has exactly the keys and shapes
of RVT's `MVTSingle` (RVT's checkpoints hold them under `mvt1.`; see mvpdata.policies.rvt.rvt_io), and
`forward` does RVT's operations in RVT's order (its sizes: mvpdata.configs.models.RVTConfig):

    img (B, V, 10, S, S)  --input_preprocess (1x1 conv, LeakyReLU 0.02)-->  d0 (B V, 64, S, S)
    d0  --patchify (conv k = stride = patch, GroupNorm(4), LeakyReLU)--> (B, 64, V, g, g)
    proprio (B, 4) --proprio_preprocess (dense, GroupNorm(4), LeakyReLU)--> (B, 64), repeated per token
    concat -> (B, V g g, 128) + pos_encoding (1, V g g, 128)          [pe_fix: image tokens only]
    lang_emb (B, 77, 512) --lang_preprocess (dense, GroupNorm(4), LeakyReLU)--> (B, 77, 128), prepended
    fc_bef_attn (128 -> 512); layers[:depth/2] within each view (image tokens only);
    layers[depth/2:] over language + all views (self_cross_ver 1); language dropped; fc_aft_attn
    translation: up0 (conv k=patch, bilinear upsample to S, conv), concatenated with d0
    (inp_pre_con), final (3x3 conv), trans_decoder (3x3 conv -> 1 channel): `trans` (B, V, S, S)
    features (feat_ver 0): per view the max over tokens, and the sum of the full-resolution
    features weighted by the softmax of the *detached* heatmap; feat_fc (3-layer ReLU MLP) ->
    `feat` (B, 3 x 72 rotation bins + 2 gripper + 2 collision logits)  (rot_ver 0)

Only RVT-1's switches are built (add_corr, add_pixel_loc, add_depth, pe_fix, inp_pre_pro,
inp_pre_con, self_cross_ver 1, feat_ver 0, rot_ver 0, no convex upsampling, no second stage).

3D-MVP's split (docs/policy.md, "the encoder"): the encoder E is everything before language
enters: input_preprocess, patchify, pos_encoding, fc_bef_attn and the first `lang_layer` attention
layers, run on views alone (the proprio half of each token is zero there); the action decoder D
is proprio_preprocess, lang_preprocess, the remaining layers and every head. `encoder_keys()`
names E's parameters. The configuration `lang_layer` generalises RVT's depth/2 so that the
paper's own sizes (8 encoder layers, then 2 decoder layers with language) fit the same module.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from mvpdata.configs.models import RVTConfig

LRELU_SLOPE = 0.02


# ---------------------------------------------------------------------------------- blocks
def _init_like_rvt(weight: torch.Tensor, bias: torch.Tensor, activation: str | None) -> None:
    if activation is None:
        nn.init.xavier_uniform_(weight, gain=nn.init.calculate_gain("linear"))
    else:  # "lrelu", the only activation RVT-1 uses
        nn.init.kaiming_uniform_(weight, a=LRELU_SLOPE, nonlinearity="leaky_relu")
    nn.init.zeros_(bias)


class Conv2DBlock(nn.Module):
    """conv2d (replicate padding, kernel // 2 unless given) -> optional GroupNorm(4) -> optional LeakyReLU."""

    def __init__(self, cin: int, cout: int, kernel: int, stride: int = 1, norm: bool = False,
                 activation: str | None = "lrelu", padding: int | None = None):
        super().__init__()
        self.conv2d = nn.Conv2d(cin, cout, kernel, stride, padding=kernel // 2 if padding is None else padding,
                                padding_mode="replicate")
        _init_like_rvt(self.conv2d.weight, self.conv2d.bias, activation)
        self.norm = nn.GroupNorm(4, cout) if norm else None
        self.activation = nn.LeakyReLU(LRELU_SLOPE) if activation else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv2d(x)
        if self.norm is not None:
            x = self.norm(x)
        return self.activation(x) if self.activation is not None else x


def upsample_taps(size_in: int, size_out: int, kernel: int, *, dtype=torch.float32, device=None) -> torch.Tensor:
    """(kernel, size_out, size_in): tap a of a kernel-wide convolution (replicate padding, kernel // 2)
    after 1-D linear upsampling from size_in to size_out (align_corners=False), as one matrix per
    tap: row r reads the upsampled signal at clamp(r + a - kernel // 2)."""
    eye = torch.eye(size_in, dtype=torch.float64)[:, None, :]
    up = F.interpolate(eye, size=size_out, mode="linear", align_corners=False)[:, 0, :].T  # (out, in)
    rows = (torch.arange(size_out)[None, :] + torch.arange(kernel)[:, None] - kernel // 2).clamp(0, size_out - 1)
    return up[rows].to(dtype=dtype, device=device)


def upsample_conv(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, size_out: int,
                  folded: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
    """conv2d(weight, bias, replicate padding k // 2) of the bilinear upsampling (align_corners=False)
    of x (N, Cin, h, w) to (size_out, size_out), without making the upsampled image: both steps are
    linear and separable, so the k x k taps fold into per-tap (size_out, h) and (size_out, w)
    interpolation matrices. -> (N, Cout, size_out, size_out), equal to the two steps up to float
    rounding at a fraction of the work (RVT's up0 at 66 px and patch 11: about 20x fewer FLOPs).
    folded: fold_upsample_conv(weight, h, w, size_out), if already made (the same bits)."""
    rows, w_cols = folded if folded is not None else fold_upsample_conv(weight, x.shape[-2], x.shape[-1], size_out)
    z = torch.einsum("nipq,oiacq->noapc", x, w_cols)  # (N, Cout, k, h, S)
    y = torch.einsum("arp,noapc->norc", rows, z)
    return y if bias is None else y + bias[None, :, None, None]


def fold_upsample_conv(weight: torch.Tensor, h: int, w: int, size_out: int) -> tuple[torch.Tensor, torch.Tensor]:
    """upsample_conv's two products that depend on the weight (Cout, Cin, k, k) and the sizes
    alone: the row taps (k, S, h) and the weight with the column taps folded in (Cout, Cin, k, S, w)."""
    k = weight.shape[-1]
    rows = upsample_taps(h, size_out, k, dtype=weight.dtype, device=weight.device)  # (k, S, h)
    cols = rows if w == h else upsample_taps(w, size_out, k, dtype=weight.dtype, device=weight.device)
    return rows, torch.einsum("oiab,bcq->oiacq", weight, cols)


class Conv2DUpsampleBlock(nn.Module):
    """conv (kernel k) -> bilinear upsampling to out_size -> conv (kernel k, made odd).

    RVT's layers and parameter names (conv_up.0, conv_up.2); the upsampling and the second
    convolution run fused (upsample_conv) unless fused is False, which runs them as written."""

    def __init__(self, cin: int, cout: int, kernel: int, out_size: int, fused: bool = True):
        super().__init__()
        self.fused, self.out_size = fused, out_size
        self._fold: tuple | None = None  # (key, folded): the weight's fold, kept while no gradient is wanted
        self.conv_up = nn.Sequential(
            Conv2DBlock(cin, cout, kernel, 1),
            nn.Upsample(size=out_size, mode="bilinear", align_corners=False),
            Conv2DBlock(cout, cout, kernel + 1 if kernel % 2 == 0 else kernel, 1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.fused:
            return self.conv_up(x)
        last = self.conv_up[2]
        x = self.conv_up[0](x)
        y = upsample_conv(x, last.conv2d.weight, last.conv2d.bias, self.out_size, self._folded(last.conv2d.weight, x))
        if last.norm is not None:
            y = last.norm(y)
        return last.activation(y) if last.activation is not None else y

    def _folded(self, weight: torch.Tensor, x: torch.Tensor) -> tuple | None:
        """The weight's fold (fold_upsample_conv) kept between forwards in eval mode without a
        gradient (an evaluation's every step, where it was a fifth of up0's work); remade when
        the weight changes (its version counter, storage, dtype or device) or the sizes do. None
        in training: the fold is part of the graph."""
        if self.training or (torch.is_grad_enabled() and weight.requires_grad):
            self._fold = None
            return None
        key = (weight._version, weight.data_ptr(), weight.dtype, weight.device, tuple(x.shape[-2:]))
        if self._fold is None or self._fold[0] != key:
            self._fold = (key, fold_upsample_conv(weight, x.shape[-2], x.shape[-1], self.out_size))
        return self._fold[1]


class DenseBlock(nn.Module):
    """linear -> optional GroupNorm(4) -> optional LeakyReLU."""

    def __init__(self, fin: int, fout: int, norm: bool = False, activation: str | None = None):
        super().__init__()
        self.linear = nn.Linear(fin, fout)
        _init_like_rvt(self.linear.weight, self.linear.bias, activation)
        self.norm = nn.GroupNorm(4, fout) if norm else None
        self.activation = nn.LeakyReLU(LRELU_SLOPE) if activation else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.linear(x)
        if self.norm is not None:
            x = self.norm(x)
        return self.activation(x) if self.activation is not None else x


class PreNorm(nn.Module):
    def __init__(self, dim: int, fn: nn.Module):
        super().__init__()
        self.fn = fn
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fn(self.norm(x))


class GEGLU(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x, gates = x.chunk(2, dim=-1)
        return x * F.gelu(gates)


class FeedForward(nn.Module):
    def __init__(self, dim: int, mult: int = 4):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(dim, dim * mult * 2), GEGLU(), nn.Linear(dim * mult, dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class Attention(nn.Module):
    """Multi-head self-attention: q and (k, v) projections without bias, dropout on the attention
    probabilities (the same maths as RVT's einsum path, through scaled_dot_product_attention)."""

    def __init__(self, dim: int, heads: int, dim_head: int, dropout: float):
        super().__init__()
        inner = heads * dim_head
        self.heads, self.dropout_p = heads, dropout
        self.to_q = nn.Linear(dim, inner, bias=False)
        self.to_kv = nn.Linear(dim, inner * 2, bias=False)
        self.to_out = nn.Linear(inner, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, _ = x.shape
        h = self.heads
        q = self.to_q(x)
        k, v = self.to_kv(x).chunk(2, dim=-1)
        q, k, v = (t.view(b, n, h, -1).transpose(1, 2) for t in (q, k, v))
        out = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout_p if self.training else 0.0)
        return self.to_out(out.transpose(1, 2).reshape(b, n, -1))


# ---------------------------------------------------------------------------------- the network
class RVTEncoder(nn.Module):
    """3D-MVP's encoder E of the network: the parameters of RVTMVT before language enters, under
    the same names. encode(img (B, V, 10, S, S)) -> (B, V g g, attn_dim) tokens, view-major."""

    def __init__(self, cfg: RVTConfig = RVTConfig()):
        super().__init__()
        self._build(cfg, full=False)

    def _build(self, cfg: RVTConfig, full: bool) -> None:
        # registered in RVT's order, so that state_dict() lists keys as RVT's does
        self.cfg = c = cfg
        im, g = c.im_channels, c.grid
        self.input_dim_before_seq = 2 * im
        self.pos_encoding = nn.Parameter(torch.randn(1, g * g * c.num_img, 2 * im))
        self.input_preprocess = Conv2DBlock(c.in_channels, im, 1, 1)
        if full:
            self.proprio_preprocess = DenseBlock(c.proprio_dim, im, norm=True, activation="lrelu")
        self.patchify = Conv2DBlock(im, im, c.img_patch_size, c.img_patch_size, norm=True, padding=0)
        if full:
            self.lang_preprocess = DenseBlock(c.lang_dim, 2 * im, norm=True, activation="lrelu")
        self.fc_bef_attn = DenseBlock(2 * im, c.attn_dim)
        if full:
            self.fc_aft_attn = DenseBlock(c.attn_dim, 2 * im)
        self.layers = nn.ModuleList(
            nn.ModuleList([PreNorm(c.attn_dim, Attention(c.attn_dim, c.attn_heads, c.attn_dim_head, c.attn_dropout)),
                           PreNorm(c.attn_dim, FeedForward(c.attn_dim))])
            for _ in range(c.depth if full else c.lang_at))

    def stem(self, img: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, V, C, S, S) -> (d0 (B V, im, S, S) full-resolution features, patches (B, V g g, im))."""
        c = self.cfg
        b, v, ch, h, w = img.shape
        if (v, ch, h, w) != (c.num_img, c.in_channels, c.img_size, c.img_size):
            raise ValueError(f"img of shape {tuple(img.shape[1:])}, the network takes "
                             f"{(c.num_img, c.in_channels, c.img_size, c.img_size)}")
        d0 = self.input_preprocess(img.reshape(b * v, ch, h, w))
        ins = self.patchify(d0)  # (B V, im, g, g)
        ins = ins.view(b, v, c.im_channels, c.grid * c.grid)  # view-major, row-major tokens
        return d0, ins.transpose(2, 3).reshape(b, v * c.grid * c.grid, c.im_channels)

    def tokens(self, patches: torch.Tensor, proprio_feat: torch.Tensor | None) -> torch.Tensor:
        """(B, T, im) patch features and (B, im) proprio features (None: zeros, as the encoder is
        pretrained) -> (B, T, 2 im) tokens with the position encoding."""
        b, t, im = patches.shape
        p = patches.new_zeros(b, t, im) if proprio_feat is None else proprio_feat[:, None, :].expand(b, t, im)
        return torch.cat([patches, p], dim=-1) + self.pos_encoding

    def run_layers(self, x: torch.Tensor, start: int, stop: int, n_lang: int) -> torch.Tensor:
        """Attention layers [start, stop) over (B, L + V g g, attn_dim): within-view layers on the
        image tokens (the L language tokens, if any, are passed through untouched)."""
        c = self.cfg
        b, n, d = x.shape
        for i in range(start, stop):
            attn, ff = self.layers[i]
            if i < c.within:
                lx, imgx = x[:, :n_lang], x[:, n_lang:].reshape(b * c.num_img, c.grid * c.grid, d)
                imgx = attn(imgx) + imgx
                imgx = ff(imgx) + imgx
                x = torch.cat([lx, imgx.view(b, -1, d)], dim=1) if n_lang else imgx.view(b, -1, d)
            else:
                x = attn(x) + x
                x = ff(x) + x
        return x

    def encode(self, img: torch.Tensor, extra: torch.Tensor | None = None) -> torch.Tensor:
        """The encoder E: (B, V, C, S, S) -> (B, V g g, attn_dim). extra (B, V g g, 2 im), if given,
        is added to the tokens before fc_bef_attn (the masked autoencoder's mask token)."""
        _, patches = self.stem(img)
        tok = self.tokens(patches, None)
        if extra is not None:
            tok = tok + extra
        return self.run_layers(self.fc_bef_attn(tok), 0, self.cfg.lang_at, 0)

    def forward(self, img: torch.Tensor) -> torch.Tensor:
        return self.encode(img)


class RVTMVT(RVTEncoder):
    """forward(img (B, V, 10, S, S), proprio (B, 4), lang_emb (B, 77, 512)) ->
    {"trans": (B, V, S, S) heatmap logits, "feat": (B, 220) rotation / gripper / collision logits}.

    img's channels as RVT builds them: cube xyz (3), RGB in [0, 1] (3), depth (1), pixel location
    (3): mvpdata.contract.CHANNELS."""

    def __init__(self, cfg: RVTConfig = RVTConfig()):
        nn.Module.__init__(self)
        self._build(cfg, full=True)
        c, im = cfg, cfg.im_channels
        self.up0 = Conv2DUpsampleBlock(2 * im, im, c.img_patch_size, c.img_size)
        self.final = Conv2DBlock(im + im, im, 3, 1)
        self.trans_decoder = Conv2DBlock(c.final_dim, 1, 3, 1, activation=None)
        fc = 2 * im + c.final_dim
        self.feat_fc = nn.Sequential(nn.Linear(c.num_img * fc, fc), nn.ReLU(), nn.Linear(fc, fc // 2), nn.ReLU(),
                                     nn.Linear(fc // 2, c.feat_dim))

    def forward(self, img: torch.Tensor, proprio: torch.Tensor, lang_emb: torch.Tensor) -> dict:
        c = self.cfg
        b = img.shape[0]
        v, g, im, s = c.num_img, c.grid, c.im_channels, c.img_size
        d0, patches = self.stem(img)
        x = self.fc_bef_attn(self.tokens(patches, self.proprio_preprocess(proprio)))
        x = self.run_layers(x, 0, c.lang_at, 0)
        # RVT applies fc_bef_attn to language and image tokens in one call; a Linear acts per token
        lang = self.lang_preprocess(lang_emb.reshape(b * c.lang_len, c.lang_dim)).view(b, c.lang_len, -1)
        x = self.run_layers(torch.cat([self.fc_bef_attn(lang), x], dim=1), c.lang_at, c.depth, c.lang_len)
        x = self.fc_aft_attn(x[:, c.lang_len:])  # (B, V g g, 2 im)
        x = x.view(b, v, g, g, 2 * im).permute(0, 4, 1, 2, 3)  # (B, 2 im, V, g, g)
        feat_max = x.amax(dim=(-1, -2)).reshape(b, -1)  # channel-major, as RVT flattens it
        x = x.transpose(1, 2).reshape(b * v, 2 * im, g, g)
        u = self.final(torch.cat([self.up0(x), d0], dim=1))
        trans = self.trans_decoder(u).view(b, v, s, s)
        hm = F.softmax(trans.detach().view(b, v, s * s), 2).view(b * v, 1, s, s)
        feat_hm = (hm * u).sum(dim=(2, 3)).view(b, -1)  # view-major
        return {"trans": trans, "feat": self.feat_fc(torch.cat([feat_max, feat_hm], dim=-1))}

    def encoder_keys(self) -> list[str]:
        """Names (state_dict keys) of the encoder E's parameters (those of RVTEncoder)."""
        c = self.cfg
        prefixes = ("pos_encoding", "input_preprocess.", "patchify.", "fc_bef_attn.") + tuple(
            f"layers.{i}." for i in range(c.lang_at))
        return [k for k in self.state_dict() if k.startswith(prefixes)]

    def load_encoder(self, state: dict) -> None:
        """Load an RVTEncoder's state_dict (train mae's encoder.pt); every one of its keys must fit."""
        missing, unexpected = self.load_state_dict(state, strict=False)
        if unexpected:
            raise ValueError(f"encoder weights with keys this network lacks: {unexpected[:5]}")
        absent = set(self.encoder_keys()) - set(state)
        if absent:
            raise ValueError(f"encoder weights lack {sorted(absent)[:5]}")


def split_feat(feat: torch.Tensor, rot_bins: int = 72) -> dict:
    """RVT's (B, 3 bins + 4) feature logits -> rot (B, 3, bins), grip (B, 2), collide (B, 2)."""
    b = feat.shape[0]
    n = 3 * rot_bins
    return {"rot": feat[:, :n].view(b, 3, rot_bins), "grip": feat[:, n:n + 2], "collide": feat[:, n + 2:n + 4]}


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def model_flops(cfg: RVTConfig, fused: bool = True) -> float:
    """Forward multiply-adds x 2 per sample (convolutions, dense layers, attention), a close estimate;
    fused: up0 as the network runs it (upsample_conv), else as RVT writes it (a convolution over the
    upsampled image)."""
    v, s, g, im, d = cfg.num_img, cfg.img_size, cfg.grid, cfg.im_channels, cfg.attn_dim
    p, inner = cfg.img_patch_size, cfg.attn_heads * cfg.attn_dim_head
    t, L = v * g * g, cfg.lang_len
    macs = v * s * s * cfg.in_channels * im  # input_preprocess
    macs += v * g * g * im * im * p * p  # patchify
    macs += L * cfg.lang_dim * 2 * im + (t + L) * 2 * im * d + t * d * 2 * im  # lang, fc_bef, fc_aft
    for i in range(cfg.depth):
        n, ctx = (t, g * g) if i < cfg.within else ((t + L, t + L) if i >= cfg.lang_at else (t, t))
        macs += n * d * inner * 3 + n * inner * d + 2 * n * ctx * inner + n * d * 8 * d + n * 4 * d * d
    k2 = p + 1 if p % 2 == 0 else p
    macs += v * (g + (1 - p % 2)) ** 2 * 2 * im * im * p * p  # up0's first convolution, on the grid
    if fused:  # upsample_conv's three products
        macs += im * im * k2 * s * g * k2 + v * im * k2 * g * s * im * g + v * im * s * s * k2 * g
    else:
        macs += v * s * s * im * im * k2 * k2
    macs += v * s * s * (2 * im * im * 9 + im * 9)  # final, trans_decoder
    return 2.0 * macs


