"""RVT's language slot from CLIP: the BPE tokenizer, the text transformer, both weight layouts
(a TorchScript archive like OpenAI's RN50.pt, a plain state_dict), refusal of crafted files, and a
policy trained and evaluated with it. Weights and vocabulary are made here: nothing is downloaded."""

import gzip
import io
import json
import os
import pickle
import zipfile

import pytest
import torch

from mvpdata.models.clip_text import ClipEmbedder, ClipText, ClipTokenizer, bytes_to_unicode, load_clip_text

WORDS = ["close", "the", "red", "jar", "push", "button", "then", "slide", "block", "to", "target", "green"]


def write_vocab(path):
    """A BPE vocabulary in CLIP's layout: a header line, then merges 'a b' by rank."""
    merges, seen = [], set()
    for w in WORDS:
        sym = list(w[:-1]) + [w[-1] + "</w>"]
        while len(sym) > 1:  # merge left to right: every prefix of the word becomes a symbol
            m = (sym[0], sym[1])
            if m not in seen:
                seen.add(m)
                merges.append(m)
            sym = [sym[0] + sym[1]] + sym[2:]
    text = "#version: test\n" + "\n".join(f"{a} {b}" for a, b in merges) + "\n"
    with gzip.open(path, "wt", encoding="utf-8") as f:
        f.write(text)
    return 512 + len(merges) + 2


@pytest.fixture(scope="module")
def clip_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("clip")
    n = write_vocab(d / "bpe_simple_vocab_16e6.txt.gz")
    torch.manual_seed(0)
    model = ClipText(vocab=n, width=512, layers=2).eval()  # RN50's width: RVT's lang_dim
    torch.jit.save(torch.jit.script(model), d / "RN50.pt")  # OpenAI's layout: a TorchScript archive
    state = {**model.state_dict(), "visual.conv1.weight": torch.zeros(1), "text_projection": torch.zeros(512, 64)}
    state.pop("mask", None)
    torch.save(state, d / "state.pt")
    return d, model, n


def test_the_tokenizer_merges_by_rank_and_wraps_in_start_and_end(clip_files):
    d, _, n = clip_files
    tok = ClipTokenizer(d / "bpe_simple_vocab_16e6.txt.gz")
    ids = tok.encode("Close  the RED jar!")
    assert [tok_id for tok_id in ids] == [tok.encoder["close</w>"], tok.encoder["the</w>"], tok.encoder["red</w>"],
                                          tok.encoder["jar</w>"], tok.encoder[bytes_to_unicode()[ord("!")] + "</w>"]]
    t = tok.tokenize(["close the jar", "push"])
    assert t.shape == (2, 77) and t[0, 0] == n - 2 and t[0, 4] == n - 1 and (t[0, 5:] == 0).all()
    assert t[1, :3].tolist() == [n - 2, tok.encoder["push</w>"], n - 1]
    # a word the merges do not cover falls back to smaller pieces, never fails
    assert tok.encode("jars") == [tok.encoder["ja"], tok.encoder["r"], tok.encoder["s</w>"]]
    with pytest.raises(ValueError, match="too long"):
        tok.tokenize([" ".join(["close"] * 80)])
    (d / "bad.gz").write_bytes(b"not gzip")
    with pytest.raises(ValueError, match="bad.gz"):
        ClipTokenizer(d / "bad.gz")


def test_both_weight_layouts_give_the_same_embeddings(clip_files):
    d, model, n = clip_files
    tokens = torch.randint(0, n, (2, 77))
    ref = model(tokens)
    for f in ("RN50.pt", "state.pt"):
        assert torch.equal(load_clip_text(d / f)(tokens), ref)
    emb = ClipEmbedder(d / "RN50.pt")(["close the red jar", "push the green button"])
    assert emb.shape == (2, 77, 512) and not torch.allclose(emb[0], emb[1])
    # causal: a position sees only what comes before it, as in CLIP
    tok = ClipTokenizer(d / "bpe_simple_vocab_16e6.txt.gz")
    a = model(tok.tokenize(["close the red jar"]))
    b = model(tok.tokenize(["close the green jar"]))
    assert torch.equal(a[0, :3], b[0, :3]) and not torch.allclose(a[0, 3], b[0, 3])


class _Evil:
    def __reduce__(self):
        return (os.system, ("touch " + _Evil.marker,))


def test_a_crafted_torchscript_archive_runs_nothing(tmp_path):
    _Evil.marker = str(tmp_path / "pwned")
    buf = io.BytesIO()
    pickle.dump({"token_embedding": _Evil()}, buf, protocol=2)
    with zipfile.ZipFile(tmp_path / "RN50.pt", "w") as z:
        z.writestr("archive/data.pkl", buf.getvalue())
        z.writestr("archive/code/__torch__/clip.py", "")
    with pytest.raises(ValueError, match="RN50.pt.*refuses to load"):
        load_clip_text(tmp_path / "RN50.pt")
    assert not (tmp_path / "pwned").exists()


def test_a_policy_trains_and_acts_with_clip_embeddings(clip_files, tmp_path):
    from click.testing import CliRunner

    from mvpdata.cli import main
    from mvpdata.configs.stages import DemoParams
    from mvpdata.stages.collect_demos import collect_demos

    d, _, _ = clip_files
    collect_demos(["close_jar"], tmp_path / "d.zarr", params=DemoParams(episodes=1, image_size=64, camera_every=40),
                  progress=False)
    r = CliRunner().invoke(main, ["train", "policy", "--demos", str(tmp_path / "d.zarr"), "--out", str(tmp_path / "p"),
                                  "--arch", "small", "--image-size", "44", "--steps", "2", "--batch-size", "2",
                                  "--warmup", "1", "--clip-weights", str(d / "RN50.pt"), "--workers", "0", "--quiet"])
    assert r.exit_code == 0, r.output
    man = json.loads((tmp_path / "p" / "manifest.json").read_text())
    assert man["identity"]["text"] == "clip" and set(man["identity"]["text_files"]) == {"clip_weights", "clip_vocab"}
    r = CliRunner().invoke(main, ["eval", "--policy", str(tmp_path / "p"), "--tasks", "close_jar", "--episodes", "1",
                                  "--max-steps", "1", "--out", str(tmp_path / "ev"), "--quiet"])
    assert r.exit_code == 0, r.output
    # another weights file than the one trained with is refused
    other = tmp_path / "other.pt"
    torch.save(ClipText(vocab=600, width=512, layers=1).state_dict(), other)
    r = CliRunner().invoke(main, ["eval", "--policy", str(tmp_path / "p"), "--tasks", "close_jar", "--episodes", "1",
                                  "--clip-weights", str(other), "--out", str(tmp_path / "ev2"), "--quiet"])
    assert r.exit_code == 1 and "sha256 differs" in r.output
