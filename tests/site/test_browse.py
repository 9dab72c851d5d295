"""mvpdata browse: a static site of real stores, runs, an evaluation and a study, every link and
asset inside the site, no outside URL, the same bytes from the same inputs; opened in a real
browser where one is installed."""

import json
import os
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

from mvpdata.configs.stages import DemoParams, EvalParams, PointParams, ViewParams
from mvpdata.configs.train import PolicyParams, rvt_train_config
from mvpdata.core.files import LinkRefused
from mvpdata.core.manifest import read_manifest
from mvpdata.site.browse import browse
from mvpdata.site.html import SiteWriter
from mvpdata.stages.build_points import build_points
from mvpdata.stages.collect_demos import collect_demos
from mvpdata.stages.eval import evaluate
from mvpdata.stages.render_views import render_views_stage
from mvpdata.train.policy import train_policy

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    d = tmp_path_factory.mktemp("made")
    build_points("builtin:pybullet", d / "points.zarr", params=PointParams(points=500), uids=["duck", "mug"], progress=False)
    render_views_stage(d / "points.zarr", d / "views.zarr", params=ViewParams(image_size=22), progress=False)
    collect_demos(["close_jar"], d / "demos.zarr", params=DemoParams(episodes=1, image_size=64, camera_every=20),
                  progress=False)
    train_policy(d / "demos.zarr", d / "policy", params=PolicyParams(arch="small", image_size=44),
                 train=rvt_train_config(steps=2, batch_size=2, warmup=1, ckpt_every=2, log_every=1), workers=0,
                 progress=False)
    evaluate(d / "policy", d / "eval", tasks=["close_jar"], params=EvalParams(episodes=2, max_steps=2), save_frames=1,
             progress=False)
    (d / "notes.txt").write_text("not an output")
    paths = [d / "points.zarr", d / "views.zarr", d / "demos.zarr", d / "policy", d / "eval",
             ROOT / "studies" / "table1.toml", d / "notes.txt"]
    man = browse(paths, d / "site", sample=2, progress=False)
    return d, paths, man


class Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs: list[str] = []

    def handle_starttag(self, tag, attrs):
        for k, v in attrs:
            if k in ("href", "src") and v is not None:
                self.refs.append(v)


def _pages(site: Path) -> list[Path]:
    return sorted(site.rglob("*.html"))


def test_the_site_has_a_page_of_each_kind_and_names_what_it_could_not_show(made):
    d, paths, man = made
    site = d / "site"
    kinds = {it["kind"] for it in man["items"] if it["status"] == "ok"}
    assert kinds == {"point store", "views store", "demos store", "run", "eval", "study"}
    failed = [it for it in man["items"] if it["status"] == "failed"]
    assert len(failed) == 1 and "notes.txt" in failed[0]["reason"] and "\n" not in failed[0]["reason"]
    index = (site / "index.html").read_text()
    assert "notes.txt" in index and index.count('href="pages/') == 6
    eval_page = next(site.glob("pages/eval-*.html")).read_text()
    assert "frames-close_jar-" in eval_page  # the rollout eval saved
    assert "close_jar" in next(site.glob("pages/demos-store-*.html")).read_text()
    study = next(site.glob("pages/study-*.html")).read_text()
    assert "rvt-scratch" in study and study.count('">record</a>') == 8
    # the study's records are copies inside the site, the same records
    rec = json.loads((site / "records/table1/rvt-scratch/seed-0.json").read_text())
    assert rec == json.loads((ROOT / "results/table1/rvt-scratch/seed-0.json").read_text())
    assert man["summary"]["bytes"] == sum(os.path.getsize(site / k) for k in man["outputs"])


def test_every_link_and_asset_resolves_inside_the_site_and_no_page_names_an_outside_url(made):
    d, _, _ = made
    site = (d / "site").resolve()
    pages = _pages(site)
    assert len(pages) == 9  # the index, 6 inputs' pages, the demos store's one episode and the eval's rollout
    for page in pages:
        text = page.read_text()
        assert "http://" not in text and "https://" not in text and "//cdn" not in text, page
        parser = Links()
        parser.feed(text)
        assert parser.refs, page
        for ref in parser.refs:
            if ref.startswith("#"):  # a link within the page: to an element it holds
                assert f'id={ref[1:]}>' in text or f'id="{ref[1:]}"' in text, (page, ref)
                continue
            url = urlparse(ref)
            assert not url.scheme and not url.netloc, (page, ref)
            target = (page.parent / unquote(url.path)).resolve()
            assert target.is_relative_to(site) and target.is_file(), (page, ref)


def test_the_same_inputs_give_the_same_site_and_a_rerun_finds_it_up_to_date(made, tmp_path):
    d, paths, man = made
    again = browse(paths, tmp_path / "site", sample=2, progress=False)
    files = {p.relative_to(d / "site") for p in (d / "site").rglob("*") if p.is_file()}
    assert files == {p.relative_to(tmp_path / "site") for p in (tmp_path / "site").rglob("*") if p.is_file()}
    for rel in files:
        if rel.name != "manifest.json":
            assert (d / "site" / rel).read_bytes() == (tmp_path / "site" / rel).read_bytes(), rel
    assert again["outputs"] == man["outputs"]
    before = (tmp_path / "site" / "index.html").stat().st_mtime_ns
    assert browse(paths, tmp_path / "site", sample=2, progress=False)["outputs"] == man["outputs"]
    assert (tmp_path / "site" / "index.html").stat().st_mtime_ns == before


def test_the_site_writes_through_no_planted_link(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    root = tmp_path / "site"
    root.mkdir()
    (root / "img").symlink_to(outside)
    w = SiteWriter(root)
    with pytest.raises(LinkRefused, match="is a link"):
        w.text("img/a.html", "x")
    (root / "index.html").symlink_to(outside / "victim.html")
    w.text("index.html", "<p>site</p>")  # the link is replaced, not written through
    assert not (outside / "victim.html").exists() and not list(outside.iterdir())
    with pytest.raises(ValueError, match="inside the site"):
        w.text("../x.html", "x")


def _browser() -> str | None:
    from cdp import find_browser

    return find_browser()


def browser_flags(exe: str, profile: Path, *, budget_ms: int) -> list[str]:
    """A headless browser that opens pages from disk (software GL for plotly), its own profile."""
    return [exe, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
            "--allow-file-access-from-files", f"--virtual-time-budget={budget_ms}", f"--user-data-dir={profile}"]


#: what the browser may say that is not the site's fault: software GL's own performance notes
#: (swiftshader stalls on a readback; plotly reads its canvas back without willReadFrequently)
HARMLESS = ("GPU stall due to ReadPixels", "willReadFrequently")


def serious(problems: list[str]) -> list[str]:
    return [p for p in problems if not any(h in p for h in HARMLESS)]


@pytest.mark.heavy
def test_a_real_browser_opens_every_page_of_a_sample_40_site_without_an_error(made, tmp_path):
    """Debian's chromium-headless-shell (.ci/run installs it), driven over the DevTools protocol,
    opens the index and every page of a `--sample 40` site from disk: each is ready (its script
    ran to the end) with no uncaught exception, console error or lost WebGL context; the point
    store's 3D views are drawn; the demos store's episode player steps frames and keyframes and
    moves the cursor of its plots; a table filters its rows; and a screenshot of each is taken."""
    from cdp import Browser

    exe = _browser()
    if exe is None:
        pytest.skip("no chromium-headless-shell or chromium on this machine (apt-get install chromium-headless-shell)")
    d, paths, _ = made
    site = tmp_path / "site40"
    browse(paths, site, sample=40, progress=False)
    pages = sorted(site.rglob("*.html"))
    assert any(p.parent.name.startswith("demos-store-") for p in pages), pages  # an episode's own page
    assert any(p.name.startswith("rollout-") for p in pages), pages  # a saved rollout's
    with Browser(exe, tmp_path / "profile") as b:
        for page in pages:
            ready = b.open(page)
            assert ready < 10, (page.name, ready)  # the script ran; the tight bound is the points page's, below
            if "plot3d" in page.read_text():  # the first 3D view scrolled into the window is drawn
                b.js("document.querySelector('div.plot3d').scrollIntoView()")
                b.wait_for("document.querySelector('div.plot3d[data-shown]') !== null", timeout=90)
            if "data-episode=" in page.read_text():
                b.js("window.scrollTo(0, 0)")
                b.wait_for("document.documentElement.dataset.plots === '1'", timeout=90)
                assert b.js("mvpPlayers[0].state().cursor") == 0
                d = json.loads(b.js("document.querySelector('div.player').dataset.episode"))
                f = min(3, d["frames"] - 1)
                st = b.js(f"mvpPlayers[0].step({f})")
                assert st["frame"] == f and st["cursor"] == f, st
                assert b.js("document.querySelector('div.player').dataset.frame") == str(f)
                st = b.js("mvpPlayers[0].key(1)")  # to the first keyframe (a rollout: step) after f
                assert st["frame"] == min([k for k in d["keyframes"] if k > f] or [d["frames"] - 1]), (st, d["keyframes"])
                assert st["cursor"] == st["frame"]
                assert b.js("mvpPlayers[0].step(-1000)")["frame"] == 0
                # the camera canvases show the recorded frame at or before the current one
                assert b.js("mvpPlayers[0].step(1)")["camera_frame"] == max(c for c in d["cam_frame"] if c <= 1)
                b.js("mvpPlayers[0].step(-1)")
                assert b.js("mvpPlayers[0].play()")["playing"] is True
                b.wait_for("mvpPlayers[0].state().frame >= 1", timeout=30)
                assert b.js("mvpPlayers[0].pause()")["playing"] is False
                if d["observations"]:  # the policy's picture follows the player
                    assert b.js("document.querySelector('img.policy-view').complete")
            assert serious(b.problems()) == [], page
            shot = b.call("Page.captureScreenshot", format="png")["data"]
            assert len(shot) > 10_000, page.name
        # a table of more than 10 rows filters: the demos store's episode table is short, so one is made
        rows = "".join(f"<tr><td>{'duck' if i % 3 else 'mug'}</td><td>{i}</td></tr>" for i in range(12))
        (site / "pages" / "filter.html").write_text(
            (site / "pages" / "point-store-points.html").read_text().split("<h1>")[0]
            + f"<table class=sortable><thead><tr><th>uid</th><th>n</th></tr></thead><tbody>{rows}</tbody></table>")
        b.open(site / "pages" / "filter.html")
        b.js("var f=document.querySelector('input.filter');f.value='mug';f.dispatchEvent(new Event('input'));")
        assert b.js("Array.prototype.filter.call(document.querySelectorAll('tbody tr'),"
                    "function(r){return r.style.display!=='none';}).length") == 4


def test_the_points_page_is_interactive_within_2_s_by_the_browsers_own_clock(made, tmp_path):
    """The page is up (scrolls, sorts, filters) within 2 s of navigation start, plotly's library
    loaded after it, only once a 3D view is on screen; and the first view is drawn (cold cache)."""
    from cdp import Browser

    exe = _browser()
    if exe is None:
        pytest.skip("no chromium-headless-shell or chromium on this machine (apt-get install chromium-headless-shell)")
    d, _, _ = made
    site = tmp_path / "site"
    browse([d / "points.zarr"], site, sample=6, progress=False)
    page = next(site.glob("pages/point-store-*.html"))
    assert '<script src="../assets/plotly.min.js"' not in page.read_text()  # no tag that blocks the page
    with Browser(exe, tmp_path / "profile") as b:
        ready = b.open(page)
        b.wait_for("performance.getEntriesByName('mvp-3d').length > 0", timeout=120)
        assert ready < 2.0, ready
        assert serious(b.problems()) == []


def test_a_page_lists_at_most_table_rows_items_and_says_where_the_rest_are(made, tmp_path, monkeypatch):
    """An 800K-object store must not make an 80 MB page: past TABLE_ROWS a table stops, and says so."""
    import mvpdata.site.pages as pages

    d, _, _ = made
    monkeypatch.setattr(pages, "TABLE_ROWS", 1)
    browse([d / "points.zarr"], tmp_path / "site", sample=0, progress=False)
    html = next((tmp_path / "site" / "pages").glob("*.html")).read_text()
    items = html[html.index("<h2>Items</h2>"):]
    items = items[:items.index("<h2>", 5)]
    assert items.count("<tr>") + items.count("<tr ") == 2  # the header and one item
    assert "the first 1 of 2 items" in items


def test_a_store_changed_in_place_makes_the_site_anew_and_a_repaired_one_is_shown_again(made, tmp_path):
    """The site's identity covers its inputs' files, not only their manifests: a chunk deleted
    from a store (its manifest unchanged) rebuilds the site, whose page of it now fails with the
    reason; the chunk put back, the page is shown again."""
    import sys

    d, _, _ = made
    store = tmp_path / "points.zarr"
    shutil.copytree(d / "points.zarr", store)

    def run() -> dict:  # each browse its own process, as a user runs it again
        subprocess.run([sys.executable, "-m", "mvpdata.cli", "browse", str(store), "--out", str(tmp_path / "site"),
                        "--sample", "0", "--quiet"], capture_output=True, text=True, timeout=300)
        return read_manifest(tmp_path / "site")

    assert run()["summary"]["failed"] == 0
    chunk = next(p for p in sorted((store / "xyz").rglob("*")) if p.is_file() and p.name != "zarr.json")
    saved = chunk.read_bytes()
    chunk.unlink()
    man = run()
    assert man["summary"]["failed"] == 1 and "xyz" in man["items"][0]["reason"]
    chunk.write_bytes(saved)
    man = run()
    assert man["summary"]["failed"] == 0 and man["summary"]["pages"] == 1


def test_browse_of_nothing_it_can_show_is_one_line_and_writes_no_site(tmp_path):
    from cli_helpers import invoke

    (tmp_path / "data").mkdir()
    for args in ([tmp_path / "missing.zarr"], [tmp_path / "data"], [tmp_path / "missing.zarr", tmp_path / "data"]):
        code, text = invoke("browse", *args, "--out", tmp_path / "site", "--quiet")
        assert code == 1 and "nothing to show" in text and "Traceback" not in text, text
        assert str(args[0]) in text.strip().splitlines()[-1] and not (tmp_path / "site").exists()


def test_a_study_says_what_it_is_once_and_settings_read_as_numbers_are_written(made):
    from mvpdata.experiments.study import load_study
    from mvpdata.site.html import pairs

    d, _, _ = made
    about = load_study(ROOT / "studies" / "table1.toml").about
    study = next((d / "site" / "pages").glob("study-*.html")).read_text()
    words = about.split(": ", 1)[1]  # past the apostrophe, which each renderer escapes its own way
    assert study.count(words) == 1
    assert "[0.45, 1e-09]" in pairs({"pose": [0.44999998807907104, 1e-9]})  # float32 noise is not shown


def test_a_folder_given_is_searched_for_what_it_holds(made, tmp_path):
    # `browse data/` as a user types it: the stores, runs and evaluations inside get their pages;
    # an earlier site inside it and a file that is none of them are left alone
    d, _, _ = made
    man = browse([d], tmp_path / "site-of-folder", sample=0, progress=False)
    kinds = sorted(it["kind"] for it in man["items"] if it["status"] == "ok")
    assert kinds == ["demos store", "eval", "point store", "run", "views store"], man["items"]
    assert len(man["items"]) == 5
    empty = tmp_path / "empty"
    (empty / "sub").mkdir(parents=True)
    with pytest.raises(ValueError, match="nor holds one"):
        browse([empty], tmp_path / "s", progress=False)


@pytest.mark.heavy
def test_forty_3d_views_on_a_page_draw_only_those_in_view_and_none_is_lost(tmp_path):
    # a browser keeps about 16 WebGL contexts a page and drops the oldest: a page of 40 views
    # draws those on screen (and within 300 px) and frees the others, so none vanishes. Scrolled
    # from top to bottom, every view is drawn when it is in the window, never more than 12 at once,
    # and the browser warns of no lost context.
    import numpy as np
    from cdp import Browser

    from mvpdata.site.html import scatter3d

    exe = _browser()
    if exe is None:
        pytest.skip("no chromium-headless-shell or chromium on this machine (apt-get install chromium-headless-shell)")
    rng = np.random.default_rng(0)
    body = "".join(scatter3d(f"p{i}", rng.random((100, 3)), rng.integers(0, 255, (100, 3), dtype=np.uint8))
                   for i in range(40))
    (tmp_path / "site").mkdir()
    site = SiteWriter(tmp_path / "site")
    site.page("pages/many.html", "forty views", "test", body, plotly=True)
    site.assets(plotly=True)
    seen: set[str] = set()
    with Browser(exe, tmp_path / "profile", width=1200, height=900) as b:
        b.open(tmp_path / "site" / "pages" / "many.html")
        height = b.js("document.body.scrollHeight")
        for y in range(0, height, 800):  # the window is 900 px: every view is in it at one of these
            b.js(f"window.scrollTo(0, {y})")
            b.js("new Promise(function(r){setTimeout(r, 300);})")  # the observer's callbacks come after a frame
            b.wait_for("Array.prototype.every.call(document.querySelectorAll('div.plot3d[data-drawn]'),"
                       "function(e){return e.dataset.shown==='1';})", timeout=120)
            drawn = b.js("Array.prototype.map.call(document.querySelectorAll('div.plot3d[data-shown]'),"
                         "function(e){return e.id;})")
            assert 1 <= len(drawn) <= 12, (y, drawn)
            seen.update(drawn)
        problems = b.problems()
    assert seen == {f"p{i}" for i in range(40)}
    assert not [p for p in problems if "context" in p.lower()], problems
    assert serious(problems) == [], problems


def test_a_studys_training_curves_overlay_every_run_whose_folder_is_here_and_labels_stay_text(made):
    # the records name their run folders; those on this disk are drawn, one trace a run, a colour a
    # row; a row label of markup reaches plotly (which draws <a>, <b> in names) without brackets
    from types import SimpleNamespace

    from mvpdata.site.result_pages import _study_curves

    d, _, _ = made
    evil = '<a href="http://example.invalid">x</a>'
    st = SimpleNamespace(rows=[SimpleNamespace(label="rvt-scratch"), SimpleNamespace(label=evil)])
    rec = {"settings": {"policy": {"options": {"out": str(d / "policy")}}, "demos": {"options": {"out": str(d / "gone")}}}}
    html = _study_curves(st, {("rvt-scratch", 0): rec, (evil, 0): rec, (evil, 1): rec}, "study-x")
    assert html.count('class="plot2d"') == 1  # the policy stage's; the demos folder is no run, "gone" is not here
    plot = json.loads(html.split('data-plot="')[1].split('"')[0].replace("&#34;", '"').replace("&quot;", '"')
                      .replace("&amp;", "&").replace("&lt;", "<").replace("&gt;", ">").replace("&#39;", "'"))
    traces = plot[0]
    assert len(traces) == 3 and [t["showlegend"] for t in traces] == [True, True, False]
    assert traces[0]["x"] == [1, 2] and all("<" not in t["name"] and ">" not in t["name"] for t in traces)
    assert traces[1]["line"]["color"] != traces[0]["line"]["color"] == "#1f77b4"
    assert _study_curves(st, {}, "study-x") == ""
