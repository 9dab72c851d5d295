"""mvpdata's RVTMVT against RVT's own mvt_single.MVT, from the same weights on the same input.

Usage: python scripts/compare_rvt.py RVT_CHECKOUT [DEPS_DIR]
RVT_CHECKOUT: a clone of NVlabs/RVT (its rvt/mvt folder is imported; pytorch3d is not needed: the
renderer module is stubbed). DEPS_DIR: a folder with einops and yacs (pip install --target DIR
einops yacs). Nothing of RVT is in this repository; this script only imports it from where it lies.
Prints the largest output and gradient differences per configuration, then loads the files
`mvpdata export rvt` writes into RVT's MVT wrapper as RVT's load_agent does (a policy strictly, an
encoder with strict=False); exits 1 if an output differs by 1e-5 or more or a load fails.
"""
import sys
import time
import types
from pathlib import Path

root = Path(sys.argv[1]).resolve()
sys.path[:0] = ([sys.argv[2]] if len(sys.argv) > 2 else []) + [str(root), str(root / "rvt")]
import torch

stub = types.ModuleType("mvt.renderer"); stub.select_feat_from_hm = None
import mvt  # the rvt/mvt folder as top-level 'mvt' (RVT's code imports it so)  # noqa: F401  (RVT's package must import)

sys.modules["mvt.renderer"] = stub
from rvt.mvt.config import get_cfg_defaults
from rvt.mvt.mvt_single import MVT

from mvpdata.configs.models import arch_config
from mvpdata.models.rvt import RVTMVT


class R:  # stub renderer: what mvt_single reads
    def __init__(self, n, s): self.num_img, self.img_size = n, (s, s)

def rvt_net(**over):
    cfg = get_cfg_defaults(); cfg.defrost()
    for k, v in over.items(): setattr(cfg, k, v)
    args = dict(cfg)
    for k in ("stage_two", "st_sca", "st_wpt_loc_aug", "st_wpt_loc_inp_no_noise", "img_aug_2"): args.pop(k)
    return MVT(**args, renderer=R(5, cfg.img_size), renderer_device="cpu")

def check(name, ours_cfg, rvt_over, bs=2, seed=0):
    torch.manual_seed(seed)
    theirs = rvt_net(**rvt_over)
    ours = RVTMVT(ours_cfg)
    sd_t = theirs.state_dict()
    sd_o = ours.state_dict()
    assert list(sd_t) == list(sd_o), set(sd_t) ^ set(sd_o)
    assert all(sd_t[k].shape == sd_o[k].shape for k in sd_t)
    ours.load_state_dict(sd_t, strict=True)
    s = ours_cfg.img_size
    img = torch.rand(bs, 5, 10, s, s) * 2 - 1
    prop = torch.randn(bs, 4); lang = torch.randn(bs, 77, 512)
    res = {}
    for mode in ("eval", "train"):
        for m in (theirs, ours):
            m.train(mode == "train")
            for mod in m.modules():
                if isinstance(mod, torch.nn.Dropout): mod.p = 0.0
        if mode == "train":
            ours.layers[0][0].fn.dropout_p = 0.0
            for l in ours.layers: l[0].fn.dropout_p = 0.0
        t0 = time.time(); a = theirs(img, proprio=prop, lang_emb=lang); t1 = time.time()
        b = ours(img, prop, lang); t2 = time.time()
        for k in ("trans", "feat"):
            d = (a[k] - b[k]).abs().max().item()
            res[(mode, k)] = d
        if mode == "train":
            (a["trans"].square().mean() + a["feat"].square().mean()).backward()
            (b["trans"].square().mean() + b["feat"].square().mean()).backward()
            gt = {k: p.grad for k, p in theirs.named_parameters()}
            gmax = max((gt[k] - p.grad).abs().max().item() / (gt[k].abs().max().item() + 1e-12) for k, p in ours.named_parameters())
            res[("train", "grad rel")] = gmax
    print(name, f"{len(sd_t)} tensors, {sum(v.numel() for v in sd_t.values())} parameters;",
          "max |diff|:", {f"{m}/{k}": f"{v:.2e}" for (m, k), v in res.items()}, f"(RVT {t1-t0:.2f}s, ours {t2-t1:.2f}s)")
    return res

torch.set_num_threads(2)
r1 = check("rvt-1 @220", arch_config("rvt"), {})
r2 = check("small @44", arch_config("small", img_size=44),
           dict(depth=4, im_channels=32, final_dim=32, attn_dim=128, attn_heads=4, attn_dim_head=32, attn_dropout=0.0, img_size=44))
r3 = check("patch10 @40", arch_config("small", img_size=40, img_patch_size=10),
           dict(depth=4, im_channels=32, final_dim=32, attn_dim=128, attn_heads=4, attn_dim_head=32, attn_dropout=0.0, img_size=40, img_patch_size=10))
worst = max(v for r in (r1, r2, r3) for k, v in r.items() if k[1] != "grad rel")
print("worst output difference", worst, "PASS" if worst < 1e-5 else "FAIL")


# files written by `mvpdata export rvt` load into RVT's MVT wrapper as RVT's load_agent loads them
import tempfile

from mvpdata.models.rvt import RVTEncoder
from mvpdata.policies.rvt.files import save_encoder, save_policy
from mvpdata.stages.export_rvt import export_rvt


class Wrapper(torch.nn.Module):  # RVT's mvt.MVT: its network as mvt1 (its renderer has no parameters)
    def __init__(self):
        super().__init__()
        self.mvt1 = rvt_net()


tmp = Path(tempfile.mkdtemp())
torch.manual_seed(1)
ours = RVTMVT(arch_config("rvt")).eval()
save_policy(tmp / "policy.pt", ours, {})
export_rvt(tmp / "policy.pt", tmp / "policy_rvt.pth")
w = Wrapper().eval()
w.load_state_dict(torch.load(tmp / "policy_rvt.pth", map_location="cpu", weights_only=True)["model_state"])  # strict
img, prop, lang = torch.rand(1, 5, 10, 220, 220) * 2 - 1, torch.rand(1, 4), torch.randn(1, 77, 512)
a, b = w.mvt1(img, proprio=prop, lang_emb=lang), ours(img, prop, lang)
d_export = max((a[k] - b[k]).abs().max().item() for k in ("trans", "feat"))
print("exported policy: loads strictly into RVT's MVT; max output difference", d_export)
enc = RVTEncoder(arch_config("rvt"))
save_encoder(tmp / "encoder.pt", enc, {})
_, missing = export_rvt(tmp / "encoder.pt", tmp / "enc_rvt.pth")
res = Wrapper().load_state_dict(torch.load(tmp / "enc_rvt.pth", weights_only=True)["model_state"], strict=False)
enc_ok = not res.unexpected_keys and sorted(res.missing_keys) == sorted(missing)
print(f"exported encoder: strict=False, no unexpected keys, {len(res.missing_keys)} missing (the ones export printed):",
      enc_ok)
worst = max(worst, d_export)
sys.exit(0 if worst < 1e-5 and enc_ok else 1)
