"""CLIP's text encoder, as RVT uses it for its (77, 512) language slot, run on weights read from a
local file (nothing is downloaded).

RVT (rvt/utils/dataset.py `_clip_encode_text`) tokenises an instruction with CLIP's BPE tokenizer
(`clip.tokenize`: <|startoftext|>, the text's tokens, <|endoftext|>, zero-padded to 77) and keeps
the text transformer's output at every position after `ln_final` (before the projection): that
(77, 512) array is `lang_goal_embs`. The facts followed here are OpenAI's CLIP
(clip/simple_tokenizer.py, clip/model.py):

* tokenizer: text cleaned (ftfy's fix_text, HTML unescaped twice, whitespace collapsed), lower-
  cased, split by CLIP's pattern, each piece's UTF-8 bytes mapped to printable characters
  (bytes_to_unicode), then byte-pair merged by the ranks of the vocabulary file
  (`bpe_simple_vocab_16e6.txt.gz`: its lines 1 .. 48894 are the merges); ids: the 256 byte
  symbols, the same with '</w>', the merges, then <|startoftext|> and <|endoftext|>;
* text transformer: token embedding plus positional embedding, residual blocks of
  x + attn(ln_1(x)) and x + mlp(ln_2(x)) (multi-head attention with a causal mask, MLP of
  c_fc, QuickGELU x * sigmoid(1.702 x), c_proj), then ln_final. Widths, heads (width / 64) and
  layers are read off the weights (RN50: 512, 8, 12; vocabulary 49408; context 77).

The weights file: OpenAI's released `RN50.pt` (a TorchScript archive), read by a restricted
reader that builds no object it names and runs none of its code, or a plain state_dict file
(torch.save, read with weights_only=True). Only the text keys are used. mvpdata computes in fp32;
RVT runs CLIP in fp16 on its GPU, so the embeddings agree to about 1e-3, not bit for bit.
"""

from __future__ import annotations

import gzip
import html
import pickle
import zipfile
from functools import lru_cache
from pathlib import Path

import torch
from torch import nn

CONTEXT = 77
TEXT_PREFIXES = ("token_embedding.", "positional_embedding", "transformer.", "ln_final.")


# ---------------------------------------------------------------------------------- tokenizer
@lru_cache()
def bytes_to_unicode() -> dict[int, str]:
    """CLIP's reversible map of the 256 byte values to printable characters."""
    keep = list(range(ord("!"), ord("~") + 1)) + list(range(ord("¡"), ord("¬") + 1)) + list(range(ord("®"), ord("ÿ") + 1))
    chars = keep[:]
    extra = 0
    for b in range(256):
        if b not in keep:
            keep.append(b)
            chars.append(256 + extra)
            extra += 1
    return {b: chr(c) for b, c in zip(keep, chars)}


class ClipTokenizer:
    """CLIP's byte-pair tokenizer from its vocabulary file (bpe_simple_vocab_16e6.txt.gz)."""

    def __init__(self, vocab_path: str | Path):
        import regex

        path = Path(vocab_path)
        try:
            lines = gzip.open(path).read().decode("utf-8").split("\n")
        except (OSError, EOFError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: not a CLIP BPE vocabulary (gzipped text): {exc}") from None
        merges = [tuple(m.split()) for m in lines[1:49152 - 256 - 2 + 1] if m.strip()]
        if not merges or any(len(m) != 2 for m in merges):
            raise ValueError(f"{path}: not a CLIP BPE vocabulary (lines after the first must be merges 'a b')")
        symbols = list(bytes_to_unicode().values())
        vocab = symbols + [s + "</w>" for s in symbols] + ["".join(m) for m in merges]
        vocab += ["<|startoftext|>", "<|endoftext|>"]
        self.encoder = {v: i for i, v in enumerate(vocab)}
        self.ranks = {m: i for i, m in enumerate(merges)}
        self.byte_encoder = bytes_to_unicode()
        self.sot, self.eot = self.encoder["<|startoftext|>"], self.encoder["<|endoftext|>"]
        self.cache: dict[str, str] = {}
        self.pattern = regex.compile(r"""<\|startoftext\|>|<\|endoftext\|>|'s|'t|'re|'ve|'m|'ll|'d|[\p{L}]+|[\p{N}]|[^\s\p{L}\p{N}]+""",
                                     regex.IGNORECASE)
        self._regex = regex

    def _bpe(self, token: str) -> list[str]:
        if token in self.cache:
            return self.cache[token].split(" ")
        word = list(token[:-1]) + [token[-1] + "</w>"]
        while len(word) > 1:
            pairs = {(a, b) for a, b in zip(word, word[1:])}
            best = min(pairs, key=lambda p: self.ranks.get(p, float("inf")))
            if best not in self.ranks:
                break
            merged, i = [], 0
            while i < len(word):
                if i < len(word) - 1 and (word[i], word[i + 1]) == best:
                    merged.append(word[i] + word[i + 1])
                    i += 2
                else:
                    merged.append(word[i])
                    i += 1
            word = merged
        self.cache[token] = " ".join(word)
        return word

    def encode(self, text: str) -> list[int]:
        """Token ids of a text, without the start and end tokens."""
        try:
            import ftfy

            text = ftfy.fix_text(text)
        except ImportError:  # only mojibake repair is lost; plain instructions are unchanged
            pass
        text = html.unescape(html.unescape(text)).strip()
        text = self._regex.sub(r"\s+", " ", text).strip().lower()
        ids = []
        for piece in self._regex.findall(self.pattern, text):
            piece = "".join(self.byte_encoder[b] for b in piece.encode("utf-8"))
            ids.extend(self.encoder[t] for t in self._bpe(piece))
        return ids

    def tokenize(self, texts: list[str], context: int = CONTEXT) -> torch.Tensor:
        """(B, context) int64: <|startoftext|> ids <|endoftext|>, zero-padded (clip.tokenize)."""
        out = torch.zeros(len(texts), context, dtype=torch.int64)
        for i, t in enumerate(texts):
            ids = [self.sot] + self.encode(t) + [self.eot]
            if len(ids) > context:
                raise ValueError(f"instruction {t!r} is too long for CLIP's context of {context} tokens")
            out[i, :len(ids)] = torch.tensor(ids)
        return out


# ---------------------------------------------------------------------------------- text transformer
class QuickGELU(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * torch.sigmoid(1.702 * x)


class ResidualAttentionBlock(nn.Module):
    def __init__(self, width: int, heads: int):
        super().__init__()
        self.attn = nn.MultiheadAttention(width, heads)
        self.ln_1 = nn.LayerNorm(width)
        self.mlp = nn.Sequential()
        self.mlp.add_module("c_fc", nn.Linear(width, 4 * width))
        self.mlp.add_module("gelu", QuickGELU())
        self.mlp.add_module("c_proj", nn.Linear(4 * width, width))
        self.ln_2 = nn.LayerNorm(width)

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:  # x (L, B, width)
        h = self.ln_1(x)
        x = x + self.attn(h, h, h, need_weights=False, attn_mask=mask)[0]
        return x + self.mlp(self.ln_2(x))


class _Transformer(nn.Module):
    def __init__(self, width: int, layers: int, heads: int):
        super().__init__()
        self.resblocks = nn.ModuleList(ResidualAttentionBlock(width, heads) for _ in range(layers))


class ClipText(nn.Module):
    """CLIP's text transformer under CLIP's parameter names: forward(tokens (B, 77)) ->
    (B, 77, width) outputs after ln_final (RVT's lang_goal_embs)."""

    def __init__(self, vocab: int = 49408, width: int = 512, layers: int = 12, context: int = CONTEXT):
        super().__init__()
        self.token_embedding = nn.Embedding(vocab, width)
        self.positional_embedding = nn.Parameter(torch.empty(context, width))
        self.transformer = _Transformer(width, layers, width // 64)
        self.ln_final = nn.LayerNorm(width)
        self.register_buffer("mask", torch.full((context, context), float("-inf")).triu_(1), persistent=False)
        nn.init.normal_(self.token_embedding.weight, std=0.02)
        nn.init.normal_(self.positional_embedding, std=0.01)

    @classmethod
    def from_state_dict(cls, state: dict, path: str | Path = "") -> "ClipText":
        text = {k: v.float() for k, v in state.items() if k.startswith(TEXT_PREFIXES)}
        try:
            vocab, width = text["token_embedding.weight"].shape
            context = text["positional_embedding"].shape[0]
            layers = len({k.split(".")[2] for k in text if k.startswith("transformer.resblocks.")})
        except KeyError as exc:
            raise ValueError(f"{path}: no CLIP text weights ({exc} missing)") from None
        model = cls(vocab, width, layers, context)
        missing, unexpected = model.load_state_dict(text, strict=False)
        if missing or unexpected:
            raise ValueError(f"{path}: CLIP text weights do not fit (missing {missing[:3]}, unexpected {unexpected[:3]})")
        return model.eval()

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        x = self.token_embedding(tokens) + self.positional_embedding
        x = x.permute(1, 0, 2)
        for block in self.transformer.resblocks:
            x = block(x, self.mask)
        return self.ln_final(x.permute(1, 0, 2))


# ---------------------------------------------------------------------------------- reading weights
_DTYPES = {"FloatStorage": torch.float32, "HalfStorage": torch.float16, "DoubleStorage": torch.float64,
           "BFloat16Storage": torch.bfloat16, "LongStorage": torch.int64, "IntStorage": torch.int32,
           "ShortStorage": torch.int16, "CharStorage": torch.int8, "ByteStorage": torch.uint8,
           "BoolStorage": torch.bool}


class _Obj:
    """Stands for any object a TorchScript archive names: it keeps the state handed to it, nothing else."""

    def __init__(self, *args, **kwargs):
        self.state = None

    def __setstate__(self, state):
        self.state = state


class _StorageType:
    def __init__(self, name: str):
        self.dtype = _DTYPES[name]


def _rebuild_tensor(storage, offset, size, stride, *rest):
    return storage.as_strided(tuple(size), tuple(stride), offset).clone()


def read_torchscript_tensors(path: str | Path) -> dict[str, torch.Tensor]:
    """Every tensor attribute of a TorchScript archive's module tree, by dotted name, read from its
    data.pkl with an unpickler that allows only tensor rebuilding: no class of the archive is
    built and none of its code runs (torch.jit.load would run it)."""
    path = Path(path)
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        pkl = [n for n in names if n.endswith("/data.pkl") and n.count("/") == 1]
        if not pkl:
            raise ValueError(f"{path}: not a TorchScript archive (no data.pkl)")
        root = pkl[0].split("/")[0]

        class Unpickler(pickle.Unpickler):
            def find_class(self, module, name):
                if module.startswith("__torch__"):
                    return type(name, (_Obj,), {})
                if module == "torch._utils" and name in ("_rebuild_tensor_v2", "_rebuild_tensor"):
                    return _rebuild_tensor
                if module == "torch" and name in _DTYPES:
                    return _StorageType(name)
                if module == "collections" and name == "OrderedDict":
                    import collections

                    return collections.OrderedDict
                raise ValueError(f"{path}: refuses to load {module}.{name} (only tensors are read)")

            def persistent_load(self, pid):
                kind, stype, key, _loc, numel = pid[:5]
                if kind != "storage" or not isinstance(stype, _StorageType):
                    raise ValueError(f"{path}: unexpected persistent id {pid[:2]}")
                raw = bytearray(zf.read(f"{root}/data/{key}"))
                return torch.frombuffer(raw, dtype=stype.dtype)[:numel] if raw else torch.empty(0, dtype=stype.dtype)

        try:
            top = Unpickler(zf.open(pkl[0])).load()
        except ValueError:
            raise
        except Exception as exc:
            raise ValueError(f"{path}: cannot read its data.pkl ({exc})") from None
    out: dict[str, torch.Tensor] = {}

    def walk(obj, prefix: str, seen: set) -> None:
        if id(obj) in seen:
            return
        seen.add(id(obj))
        state = obj.state if isinstance(obj, _Obj) else obj
        if isinstance(state, dict):
            for k, v in state.items():
                if isinstance(v, torch.Tensor):
                    out[prefix + str(k)] = v
                elif isinstance(v, (_Obj, dict)):
                    walk(v, f"{prefix}{k}.", seen)

    walk(top, "", set())
    return out


def load_clip_text(weights: str | Path) -> ClipText:
    """ClipText with the text weights of a CLIP file (TorchScript archive or plain state_dict)."""
    from mvpdata.core.checkpoint import safe_load

    path = Path(weights)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such CLIP weights file")
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as zf:
            torchscript = any(n.endswith("/code/__torch__.py") or "/code/" in n for n in zf.namelist())
        state = read_torchscript_tensors(path) if torchscript else safe_load(path)
    else:
        state = safe_load(path)
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise ValueError(f"{path}: not a CLIP weights file")
    return ClipText.from_state_dict(state, path)


class ClipEmbedder:
    """instructions (list of B str) -> (B, 77, width) float32: RVT's lang_goal_embs."""

    def __init__(self, weights: str | Path, vocab: str | Path | None = None):
        vocab = Path(vocab) if vocab is not None else Path(weights).with_name("bpe_simple_vocab_16e6.txt.gz")
        if not vocab.is_file():
            raise FileNotFoundError(f"{vocab}: CLIP's BPE vocabulary (bpe_simple_vocab_16e6.txt.gz, in OpenAI's "
                                    "clip package) is needed beside the weights or as --clip-vocab")
        self.tokenizer = ClipTokenizer(vocab)
        self.model = load_clip_text(weights)

    @torch.no_grad()
    def __call__(self, instructions: list[str]) -> torch.Tensor:
        return self.model(self.tokenizer.tokenize(list(instructions)))
