"""A site built from hostile inputs: markup and script in every field a store, run, evaluation or
study carries onto a page; links and pictures in a study's markdown; malformed JSON of every
shape. No page may hold a script of the data's, an event-handler attribute or a URL that leads
outside the site; a malformed input gets its one-line reason and the others are still shown;
in a real browser no script of the data's runs."""

from __future__ import annotations

import json
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest
import zarr

from mvpdata.configs.stages import DemoParams, PointParams, ViewParams
from mvpdata.site.browse import browse
from mvpdata.site.html import ERROR_HOOK
from mvpdata.stages.build_points import build_points
from mvpdata.stages.collect_demos import collect_demos
from mvpdata.stages.render_views import render_views_stage
from mvpdata.store.common import read_strings, write_strings

#: markup that, if it reached a page as markup, would run: each marks the page's root element
PWN = "document.documentElement.setAttribute('data-pwned','1')"
XSS = [f"<script>{PWN}</script>", f'<img src=x onerror="{PWN}">', f'"><svg onload="{PWN}">',
       "</script><script>" + PWN + "</script>"]


def _forge_manifest(store: Path) -> None:
    """Rewrite a store's manifest to its current bytes, as anyone can (the manifest is not signed)."""
    from mvpdata.core.manifest import array_hash, metadata_hashes

    man = json.loads((store / "manifest.json").read_text())
    root = zarr.open_group(str(store), mode="r")
    for name, rec in man["outputs"].items():
        if "block_rows" in rec:
            rec["sha256"] = array_hash(root[name], rec["block_rows"])
            rec["shape"] = list(root[name].shape)
    man["metadata"] = metadata_hashes(store)
    (store / "manifest.json").write_text(json.dumps(man, indent=1))


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile-site")
    build_points("builtin:pybullet", d / "points.zarr", params=PointParams(points=300), uids=["duck", "mug"],
                 progress=False)
    render_views_stage(d / "points.zarr", d / "views.zarr", params=ViewParams(image_size=22), progress=False)
    collect_demos(["close_jar"], d / "demos.zarr", params=DemoParams(episodes=1, image_size=32, camera_every=40),
                  progress=False)
    inputs = []
    # a demos store whose episode fields are markup
    shutil.copytree(d / "demos.zarr", d / "evil-demos.zarr")
    root = zarr.open_group(str(d / "evil-demos.zarr"), mode="r+")
    metas = [json.loads(m) for m in read_strings(root["episodes"])]
    for m in metas:
        m.update(variation=XSS[0], seed=XSS[1], index=XSS[2], retries=XSS[3], instruction=XSS[1], reason=XSS[0],
                 descriptions=XSS)
    write_strings(root, "episodes", [json.dumps(m) for m in metas])
    _forge_manifest(d / "evil-demos.zarr")  # manifests are unsigned: the hostile store vouches for itself
    inputs.append(d / "evil-demos.zarr")
    # a views store whose view names are markup
    shutil.copytree(d / "views.zarr", d / "evil-views.zarr")
    zj = d / "evil-views.zarr" / "zarr.json"
    meta = json.loads(zj.read_text())
    meta["attributes"]["views"] = [XSS[i % 4] for i in range(5)]
    zj.write_text(json.dumps(meta))
    inputs.append(d / "evil-views.zarr")
    # a run whose log has a markup step, a null validation loss and a line that is a list
    run = d / "evil-run"
    run.mkdir()
    (run / "manifest.json").write_text(json.dumps({"stage": "train-mae", "params": {XSS[0]: XSS[1]},
                                                   "summary": {"steps": XSS[2]}}))
    (run / "log.jsonl").write_text("\n".join(json.dumps(x) for x in (
        {"step": XSS[0], "loss": XSS[1], "terms": {XSS[2]: 1}}, ["loss"], {"step": XSS[3], "val_loss": None})))
    inputs.append(run)
    # an evaluation whose task names and errors are markup
    ev = d / "evil-eval"
    ev.mkdir()
    (ev / "manifest.json").write_text(json.dumps({"stage": "eval", "command": XSS}))
    (ev / "results.json").write_text(json.dumps({
        "table": {XSS[0]: {"episodes": 1, "successes": 0, "success_rate": 0.0},
                  "mean": {"episodes": 1, "successes": 0, "success_rate": XSS[1]}},
        "episodes": [{"task": XSS[0], "variation": XSS[1], "seed": XSS[2], "split": XSS[3], "success": False,
                      "steps": XSS[0], "error": XSS[1]}]}))
    # its saved rollouts: a record whose every text is markup (cameras named by it too), and one
    # whose arrays are of the wrong shape (named on the page, the rest still shown)
    import numpy as np

    from mvpdata.core.files import write_npz

    (ev / "frames").mkdir()
    meta = {"actor": XSS[0], "task": XSS[1], "variation": XSS[2], "seed": XSS[3], "split": XSS[0], "success": False,
            "steps": XSS[1], "error": XSS[2], "instruction": XSS[3], "cameras": XSS, "views": XSS[:1] * 5}
    rng = np.random.default_rng(0)
    good = {"rgb": rng.integers(0, 255, (2, 4, 8, 8, 3), dtype=np.uint8), "intrinsics": np.tile(np.eye(3), (2, 4, 1, 1)),
            "extrinsics": np.tile(np.eye(4), (2, 4, 1, 1)), "gripper": np.zeros((2, 3)), "actions": np.zeros((1, 9)),
            "views": rng.integers(0, 255, (1, 5, 3, 8, 8), dtype=np.uint8), "heatmaps": np.ones((1, 5, 8, 8), np.float16),
            "meta": np.frombuffer(json.dumps(meta).encode(), np.uint8)}
    for name, arrays in ((f"{XSS[0]}-1", good), ("bad-2", {**good, "rgb": np.zeros((8, 8), np.uint8)})):
        safe = name.replace("/", "_")
        write_npz(ev / "frames" / f"{safe}.npz", arrays)
        (ev / "frames" / f"{safe}.png").write_bytes(b"\x89PNG not a picture: copied as it is, shown by name")
    inputs.append(ev)
    # a study whose about and references are markdown links, pictures, raw HTML and table breakers
    st = d / "evil.toml"
    st.write_text(f"""[study]
name = "evil"
about = {json.dumps("see [here](http://example.invalid/x) ![p](http://example.invalid/p.png) <http://example.invalid> " + XSS[0] + " [r](../../../../etc/passwd)")}
seeds = [0]
measure = "eval"

[[row]]
label = "a"
pipeline = "pipelines/compare.toml"

[[row]]
label = "a."
pipeline = "pipelines/compare.toml"

[[reference]]
label = {json.dumps("ref | [x](http://example.invalid) " + XSS[1])}
source = {json.dumps("![s](http://example.invalid/s.png)")}
values = {{ {json.dumps("t|" + XSS[0])} = 50.0 }}
""")
    inputs.append(st)
    # malformed JSON of every shape: each input fails with its reason, the others are built
    shapes = {"list-manifest": ("manifest.json", []), "list-results": ("results.json", []),
              "null-task": ("results.json", {"table": {"t": {"episodes": 1}}, "episodes": [{"task": None}]})}
    for name, (fname, value) in shapes.items():
        f = d / name
        f.mkdir()
        (f / "manifest.json").write_text(json.dumps({"stage": "eval"}))
        (f / fname).write_text(json.dumps(value))
        inputs.append(f)
    shutil.copytree(d / "points.zarr", d / "string-items.zarr")
    man = json.loads((d / "string-items.zarr" / "manifest.json").read_text())
    man["items"] = ["duck", "mug"]
    (d / "string-items.zarr" / "manifest.json").write_text(json.dumps(man))
    inputs.append(d / "string-items.zarr")
    shutil.copytree(d / "points.zarr", d / "holed.zarr")
    chunk = next(p for p in sorted((d / "holed.zarr" / "xyz").rglob("*")) if p.is_file() and p.name != "zarr.json")
    chunk.unlink()
    inputs.append(d / "holed.zarr")
    lz = d / "list-zarr"
    lz.mkdir()
    (lz / "zarr.json").write_text("[]")
    inputs.append(lz)
    inputs.append(d / "points.zarr")
    man = browse(inputs, d / "site", sample=2, progress=False)
    return d, inputs, man


class Tags(HTMLParser):
    def __init__(self):
        super().__init__()
        self.scripts: list[tuple[dict, str]] = []
        self.handlers: list[str] = []
        self.refs: list[str] = []
        self._in_script: dict | None = None
        self._text = ""

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.handlers += [f"<{tag} {k}=...>" for k in a if k.lower().startswith("on")]
        self.refs += [v for k, v in attrs if k in ("href", "src", "action", "formaction", "poster", "data") and v]
        if tag == "script":
            self._in_script, self._text = a, ""

    def handle_data(self, data):
        if self._in_script is not None:
            self._text += data

    def handle_endtag(self, tag):
        if tag == "script" and self._in_script is not None:
            self.scripts.append((self._in_script, self._text))
            self._in_script = None


def test_bad_inputs_fail_with_their_reasons_and_the_others_are_shown(hostile):
    d, inputs, man = hostile
    items = {Path(it["uid"]).name: it for it in man["items"]}
    for name in ("evil-demos.zarr", "evil-run", "evil-eval", "evil.toml", "points.zarr"):
        assert items[name]["status"] == "ok", items[name]
    reasons = {n: it["reason"] for n, it in items.items() if it["status"] == "failed"}
    assert "manifest.json must be a JSON object, not list" in reasons["list-manifest"]
    assert "results.json: eval's results must be a JSON object, not list" in reasons["list-results"]
    assert "null-task" in reasons["null-task"] or "null-task" in items.get("null-task", {}).get("uid", "")
    assert "manifest.json: items must be a list of JSON objects (found a str)" in reasons["string-items.zarr"]
    assert "list-zarr" in reasons["list-zarr"]
    assert "holed.zarr" in reasons["holed.zarr"] and "xyz" in reasons["holed.zarr"]  # not an all-zero cloud
    assert "evil-views.zarr" in reasons["evil-views.zarr"]  # view names that are not RVT's: the reader refuses
    assert all("\n" not in r for r in reasons.values())


def test_no_page_holds_a_script_handler_or_outside_url_of_the_data(hostile):
    d, _, _ = hostile
    site = (d / "site").resolve()
    pages = sorted(site.rglob("*.html"))
    # the index, the five hostile inputs that are well-formed, the demos' episode and the good rollout
    assert len(pages) == 8
    evil_eval = next(p for p in pages if p.name.startswith("eval-evil-eval")).read_text()
    assert "bad-2.npz: cannot be played" in evil_eval
    for page in pages:
        text = page.read_text()
        t = Tags()
        t.feed(text)
        assert t.handlers == [], (page.name, t.handlers)
        for attrs, body in t.scripts:
            if "src" in attrs:
                assert attrs["src"].endswith("assets/site.js"), (page.name, attrs)  # plotly: loaded by it
            else:
                assert body == ERROR_HOOK, (page.name, body[:120])
                assert "</" not in body and "data-pwned" not in body, page.name
        for ref in (r for r in t.refs if not r.startswith("#")):  # a link within the page stays in it
            url = urlparse(ref)
            assert not url.scheme and not url.netloc, (page.name, ref)
            target = (page.parent / unquote(url.path)).resolve()
            assert target.is_relative_to(site) and target.is_file(), (page.name, ref)


def test_rows_whose_names_differ_by_a_dot_keep_their_own_files(hostile):
    from mvpdata.site.html import slug

    assert slug("a") != slug("a.") and slug("a b") != slug("a-b") and slug("x/y") != slug("x-y")


def test_a_table_cell_cannot_break_the_reports_table(hostile):
    d, _, _ = hostile
    study = next((d / "site" / "pages").glob("study-*.html")).read_text()
    assert "ref \\| " not in study  # the escape is markdown's, not shown
    # the reference's label with a '|' is one header cell: the per-task table has task + 1 column,
    # and the task named 't|...' one cell of its row
    at = study.index("<th>ref | [x](http://example.invalid)")
    table = study[study.rindex("<table", 0, at):study.index("</table>", at)]
    head, body = table[:table.index("</tr>")], table[table.index("<tbody>"):]
    assert head.count("<th>") == 2
    first = body[:body.index("</tr>")]
    assert first.count("<td>") == 2 and "<td>t|&lt;script&gt;" in first


def test_a_real_browser_runs_no_script_of_the_data(hostile, tmp_path):
    from test_browse import _browser, browser_flags

    exe = _browser()
    if exe is None:
        pytest.skip("no chromium-headless-shell or chromium on this machine (apt-get install chromium-headless-shell)")
    d, _, _ = hostile
    site = (d / "site").resolve()
    flags = browser_flags(exe, tmp_path / "profile", budget_ms=4000)
    for page in [site / "index.html"] + sorted(site.rglob("pages/**/*.html")):
        dom = subprocess.run(flags + ["--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120).stdout
        assert 'data-ready="1"' in dom, page.name  # the site's own scripts ran
        root = dom[dom.find("<html"):dom.find(">", dom.find("<html")) + 1]  # where the payloads would mark
        assert "data-pwned" not in root, (page.name, root)
