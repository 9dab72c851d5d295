"""Instructions as the (77, 512) token embeddings RVT's language slot takes.

RVT feeds CLIP RN50's text-transformer outputs at all 77 token positions. CLIP's weights cannot be
fetched here (nothing is downloaded), so the offline default, "hashed", is a fixed function of
the words, the same on every machine and in every run: the lower-cased instruction is split into
words ([a-z0-9]+); word k (k < 77) becomes the unit vector drawn from a normal distribution seeded
by the word's CRC-32, at position k; the other positions are 0. It carries which words occur and
in what order (enough to tell tasks and variations apart), no meaning; and it has no weights to
train, so a policy trained on it has learnt nothing about the embedding itself.

"context" is the same words made contextual, as CLIP's outputs are: CLIP's causal transformer
leaves something of the whole instruction at every one of the 77 positions, while "hashed" puts
a colour word on one token of 77, so that early in training an image token's attention (over
77 language and all image tokens) finds the word with a weight of about 1/250. "context" gives
every position the sentence: s = (bag + ordered) / |bag + ordered|, where bag is the sum of the
word vectors (which words) and ordered the sum of each word vector times a fixed random +-1
vector of its position (which word where: "red, then blue" differs from "blue, then red", which
a bag of tokens without positions cannot tell); position k < n words holds
(word_k + s) / |word_k + s|, the positions after the words hold s. Like "hashed" it has no
weights and carries no meaning beyond the words (docs/policy.md, "language").

"lexicon" is "context" whose colour words also carry what they look like, the knowledge of the
suite's words CLIP's weights would bring and offline embeddings lack: a word that names one of
RLBench's colours (mvpdata.contract.COLOURS, rlbench/const.py) has the vector
unit(0.25 hash(word) + F(rgb)), F fixed random Fourier features of the colour's RGB (512 of them,
a Gaussian kernel of width 0.5 in RGB units, |F| about 1), so two colour words are as alike as
their colours (the kernel: red and maroon 0.61, red and blue 0.02, silver and gray 0.69), and
an image token's colour can be matched to them by one learnt map for all twenty colours instead
of twenty separate ones. Other words are as in "context".

"clip" is RVT's own: CLIP RN50's text transformer run on weights from a local file
(mvpdata.models.clip_text), with CLIP's BPE vocabulary file.
"""

from __future__ import annotations

import functools
import re
import zlib

import numpy as np
import torch

from mvpdata.contract import COLOURS, LANG_DIM, LANG_LEN, TEXT_ENCODERS

#: the lexicon's colour kernel width in RGB units (module docstring)
COLOUR_KERNEL_WIDTH = 0.5


@functools.lru_cache(maxsize=4096)
def _word_vector(word: str) -> np.ndarray:
    v = np.random.default_rng(zlib.crc32(word.encode())).standard_normal(LANG_DIM)
    return (v / np.linalg.norm(v)).astype(np.float32)


def hashed_embeddings(instructions: list[str]) -> torch.Tensor:
    """(B, 77, 512) float32 embeddings of the instructions (module docstring)."""
    out = np.zeros((len(instructions), LANG_LEN, LANG_DIM), np.float32)
    for i, text in enumerate(instructions):
        for k, w in enumerate(re.findall(r"[a-z0-9]+", text.lower())[:LANG_LEN]):
            out[i, k] = _word_vector(w)
    return torch.from_numpy(out)


@functools.lru_cache(maxsize=LANG_LEN)
def _position_signs(k: int) -> np.ndarray:
    return np.where(np.random.default_rng(zlib.crc32(f"position {k}".encode())).random(LANG_DIM) < 0.5,
                    -1.0, 1.0).astype(np.float32)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


@functools.lru_cache(maxsize=1)
def _fourier_basis() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(zlib.crc32(b"lexicon colour features"))
    return rng.standard_normal((LANG_DIM, 3)) / COLOUR_KERNEL_WIDTH, rng.uniform(0, 2 * np.pi, LANG_DIM)


def colour_features(rgb) -> np.ndarray:
    """(512,) random Fourier features of an RGB colour in [0, 1]: their dot product approximates
    exp(-|a - b|^2 / (2 w^2)), w = COLOUR_KERNEL_WIDTH."""
    omega, phase = _fourier_basis()
    return (np.sqrt(2.0 / LANG_DIM) * np.cos(omega @ np.asarray(rgb, np.float64) + phase)).astype(np.float32)


@functools.lru_cache(maxsize=4096)
def _lexicon_vector(word: str) -> np.ndarray:
    if word not in COLOURS:
        return _word_vector(word)
    return _unit(0.25 * _word_vector(word) + colour_features(COLOURS[word])).astype(np.float32)


@functools.lru_cache(maxsize=4096)
def _context_rows(text: str, lexicon: bool = False) -> np.ndarray:
    words = re.findall(r"[a-z0-9]+", text.lower())[:LANG_LEN]
    out = np.zeros((LANG_LEN, LANG_DIM), np.float32)
    if not words:
        return out
    vecs = np.stack([(_lexicon_vector if lexicon else _word_vector)(w) for w in words])
    bag = vecs.sum(0)
    ordered = sum(_position_signs(k) * v for k, v in enumerate(vecs))
    s = _unit(bag + ordered)
    out[:] = s
    for k, v in enumerate(vecs):
        out[k] = _unit(v + s)
    return out


def context_embeddings(instructions: list[str]) -> torch.Tensor:
    """(B, 77, 512) float32 contextual word embeddings of the instructions (module docstring)."""
    return torch.from_numpy(np.stack([_context_rows(t) for t in instructions]))


def lexicon_embeddings(instructions: list[str]) -> torch.Tensor:
    """(B, 77, 512) float32 contextual embeddings whose colour words carry their colour (module docstring)."""
    return torch.from_numpy(np.stack([_context_rows(t, True) for t in instructions]))


@functools.lru_cache(maxsize=4)
def _clip(weights: str, vocab: str | None):
    from mvpdata.models.clip_text import ClipEmbedder

    embed = ClipEmbedder(weights, vocab)
    cache: dict[str, torch.Tensor] = {}

    def encode(instructions: list[str]) -> torch.Tensor:
        for t in set(instructions) - set(cache):
            cache[t] = embed([t])[0]
        return torch.stack([cache[t] for t in instructions])

    return encode


def text_encoder(name: str = "hashed", clip_weights: str | None = None, clip_vocab: str | None = None):
    """The function instructions (list of B str) -> (B, 77, 512) tensor of a named text encoder;
    "clip" needs the weights file (and the vocabulary, else beside the weights)."""
    if name == "hashed":
        return hashed_embeddings
    if name == "context":
        return context_embeddings
    if name == "lexicon":
        return lexicon_embeddings
    if name == "clip":
        if not clip_weights:
            raise ValueError("the clip text encoder needs CLIP's weights file (--clip-weights)")
        return _clip(str(clip_weights), None if clip_vocab is None else str(clip_vocab))
    raise ValueError(f"unknown text encoder {name!r} (choose from {', '.join(TEXT_ENCODERS)})")
