"""`mvpdata browse PATH... --out SITE`: a self-contained static site of stores, runs, evaluations
and studies, one page per input linked from SITE/index.html, opened from disk, offline.

Each input's kind is read off it (a store's schema, a run's or an evaluation's manifest, a
study file's [study] table); one that is none of these, or cannot be read, is named with its
reason on the index and in the site's manifest, and the others are still built. The site is an
output like any other: its manifest lists every file with its size and hash, a rerun on the
same inputs finds it up to date (inputs that changed since make it anew), and the same inputs
give the same bytes. Nothing is written outside SITE, and no file is written through a link."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from mvpdata import contract
from mvpdata.site import pages as P
from mvpdata.site import result_pages as R
from mvpdata.site.html import SiteWriter, link, slug, table

KINDS = ("point store", "views store", "demos store", "run", "eval", "study")


def kind_of(path: Path) -> str:
    """What path is (one of KINDS), or ValueError naming why it is none of them."""
    if path.is_file():
        if path.suffix == ".toml":
            import tomllib

            try:
                doc = tomllib.loads(path.read_text())
            except (OSError, ValueError) as exc:
                raise ValueError(f"{path}: not a readable TOML file ({exc})") from None
            if isinstance(doc.get("study"), dict):
                return "study"
            raise ValueError(f"{path}: a TOML file without a [study] table (a pipeline file has no page of its own)")
        raise ValueError(f"{path}: a file that is not a study (.toml); give a store, run or eval folder")
    if not path.is_dir():
        raise ValueError(f"{path}: no such file or folder")
    zarr_json = path / "zarr.json"
    if zarr_json.is_file():
        try:
            meta = json.loads(zarr_json.read_text())
        except ValueError as exc:
            raise ValueError(f"{path}: its zarr.json is not JSON ({exc})") from None
        attrs = meta.get("attributes") if isinstance(meta, dict) else None
        schema = attrs.get("schema") if isinstance(attrs, dict) else None
        kinds = {contract.POINTS_SCHEMA: "point store", contract.VIEWS_SCHEMA: "views store",
                 contract.DEMOS_SCHEMA: "demos store"}
        if schema in kinds:
            return kinds[schema]
        raise ValueError(f"{path}: a zarr store of schema {schema!r}, not a point, views or demos store")
    man = path / contract.MANIFEST_NAME
    if man.is_file():
        try:
            doc = json.loads(man.read_text())
        except ValueError as exc:
            raise ValueError(f"{path}: its manifest.json is not JSON ({exc})") from None
        if not isinstance(doc, dict):
            raise ValueError(f"{path}: its manifest.json must be a JSON object, not {type(doc).__name__}")
        stage = doc.get("stage")
        if stage in ("train-mae", "train-policy"):
            return "run"
        if stage == "eval" and (path / "results.json").is_file():
            return "eval"
        raise ValueError(f"{path}: an output of {stage!r}, which has no page (stores, runs, evaluations, studies do)")
    raise ValueError(f"{path}: neither a store, a run folder, an eval folder nor a study file")


def find_inside(folder: Path, *, skip: Path | None = None, depth: int = 4) -> list[tuple[Path, str, None]]:
    """The stores, runs, evaluations and study files inside a folder that is none of them itself,
    (path, kind, None) in sorted order, at most depth folders down: no link is followed, nothing
    inside a found one is looked at, and neither skip (the site being written) nor a hidden folder
    is entered."""
    import os

    out: list[tuple[Path, str, None]] = []
    top = len(folder.parts)
    skip_at = skip.resolve() if skip is not None else None
    for here, dirs, files in os.walk(folder, followlinks=False):
        here_p = Path(here)
        dirs.sort()
        keep = []
        for d in dirs:
            q = here_p / d
            if d.startswith((".", "_")) or q.is_symlink() or q.resolve() == skip_at:
                continue
            try:
                out.append((q, kind_of(q), None))
            except (OSError, ValueError):
                if len(q.parts) - top < depth:
                    keep.append(d)
        dirs[:] = keep
        for f in sorted(files):
            q = here_p / f
            if f.endswith(".toml") and not q.is_symlink():
                try:
                    if kind_of(q) == "study":
                        out.append((q, "study", None))
                except (OSError, ValueError):
                    pass
    return out


def _fingerprint(path: Path) -> str:
    """What a page is made from: the study file and its records, or the input's manifest, its
    results and log, and every file of its folder by name, size and mtime (cheap: a stat a file),
    so that a store changed in place, or repaired after its page failed, makes the site anew."""
    import os

    h = hashlib.sha256()
    if path.is_file():
        h.update(path.read_bytes())
        try:
            from mvpdata.experiments.study import load_study

            st = load_study(path)
            for row, seed in st.runs():
                rec = st.record_path(row, seed)
                if rec.is_file() and not rec.is_symlink():
                    h.update(rec.read_bytes())
        except ValueError:
            pass
    else:
        for name in (contract.MANIFEST_NAME, "results.json", "log.jsonl"):
            f = path / name
            if f.is_file() and not f.is_symlink():
                h.update(name.encode() + f.read_bytes())
        for folder, dirs, files in os.walk(path):  # links are not followed
            dirs.sort()
            for name in sorted(files):
                st_ = os.lstat(os.path.join(folder, name))
                rel = os.path.relpath(os.path.join(folder, name), path)
                h.update(f"{rel}\0{st_.st_size}\0{st_.st_mtime_ns}\n".encode())
    return h.hexdigest()


def browse(paths: list[str | Path], out: str | Path, *, sample: int = 6, overwrite: bool = False,
           progress: bool = True) -> dict:
    """Write the site of paths into out; returns its manifest. sample: how many items of each
    input get pictures and 3D views (the first ones; a demos store's first episode of each task;
    an evaluation's saved rollouts, failures first)."""
    from tqdm import tqdm

    from mvpdata.core.manifest import file_record, new_manifest
    from mvpdata.core.outputs import finish_output, prepare_output, replace_changed

    out = Path(out)
    if sample < 0:
        raise ValueError(f"sample must be at least 0, got {sample}")
    if not paths:
        raise ValueError("give at least one store, run folder, eval folder or study file to browse")
    inputs = [Path(p) for p in paths]
    dup = sorted({str(p) for p in inputs if [q.resolve() for q in inputs].count(p.resolve()) > 1})
    if dup:
        raise ValueError(f"{', '.join(dup)}: given more than once")
    found: list[tuple[Path, str | None, str | None]] = []  # (path, kind, error)
    for p in inputs:
        try:
            found.append((p, kind_of(p), None))
        except (OSError, ValueError) as exc:
            inside = find_inside(p, skip=out) if p.is_dir() and not p.is_symlink() else []
            if inside:  # a folder such as data/ or runs/: what it holds
                found += inside
            else:
                found.append((p, None, str(exc) + (" (nor holds one)" if p.is_dir() else "")))
    seen: set[Path] = set()
    found = [f for f in found if not (f[0].resolve() in seen or seen.add(f[0].resolve()))]  # once each
    if all(k is None for _, k, _ in found):  # an empty "0 pages" site helps no one: nothing is written
        raise ValueError("nothing to show: " + "; ".join(e for _, _, e in found))
    identity = {"stage": "browse", "sample": sample, "site_version": 1,
                "inputs": [{"path": str(p), "kind": k, "error": e, "made_from": _fingerprint(p) if k else None}
                           for p, k, e in found]}
    with replace_changed():  # a site shows its inputs as they are now: other inputs make it anew
        done = prepare_output(out, identity, overwrite=overwrite, inputs=inputs, stage="browse", create=lambda: out.mkdir(parents=True))
    if done is not None:
        return done
    site = SiteWriter(out)
    names: dict[str, str] = {}
    plan = []
    for p, k, e in found:
        if k is None:
            continue
        base = f"pages/{slug(k.replace(' ', '-'))}-{slug(p.stem)}"
        rel, n = f"{base}.html", 2
        while rel in names.values():  # two inputs of one name: each its own page
            rel, n = f"{base}-{n}.html", n + 1
        names[str(p.resolve())] = rel
        plan.append((p, k, rel))
    built: list[P.Page] = []
    failures = [{"path": str(p), "reason": e} for p, k, e in found if k is None]
    order = sorted(plan, key=lambda t: t[1] == "study")  # studies last: they link to the others' pages
    for p, k, rel in tqdm(order, desc="browse", unit="page", disable=not progress):
        try:
            if k == "study":
                page = R.study_page(p, site, rel, sample, names)
            else:
                build = {"point store": P.points_page, "views store": P.views_page, "demos store": P.demos_page,
                         "run": R.run_page, "eval": R.eval_page}[k]
                page = build(p, site, rel, sample)
        except (OSError, ValueError, RuntimeError, KeyError, IndexError, TypeError, AttributeError) as exc:
            # a malformed input of a shape no check above names: its page is not shown, the others are
            msg = str(exc).splitlines()[0][:200] if str(exc) else ""
            failures.append({"path": str(p), "reason": f"{p}: cannot be shown ({type(exc).__name__}: {msg})"})
            continue
        site.page(page.rel, page.title, page.kind, page.body, plotly=page.plotly)
        built.append(page)
    site.assets(plotly=site.wants_plotly)
    built.sort(key=lambda pg: (KINDS.index(pg.kind) if pg.kind in KINDS else len(KINDS), pg.rel))
    sizes = {}
    for pg in built:
        stem = Path(pg.rel).stem
        sizes[pg.rel] = site.sizes[pg.rel] + sum(v for k, v in site.sizes.items()
                                                 if k.startswith((f"img/{stem}/", f"pages/{stem}/")))
    rows = [[pg.kind, ("html", link(pg.rel, pg.title)), pg.summary, f"{sizes[pg.rel] / 1e6:.2f} MB"] for pg in built]
    body = ("<p>Every page opens from disk, offline. Made by <code>mvpdata browse</code>.</p>"
            + table(["kind", "page", "what it holds", "size (page and pictures)"], rows))
    if failures:
        body += f"<h2>Not shown ({len(failures)})</h2>" + table(
            ["input", "why"], [[f["path"], f["reason"]] for f in failures], classes=["failed"] * len(failures))
    site.page("index.html", "mvpdata browse", "index", body)
    man = new_manifest("browse", {"sample": sample, "inputs": [str(p) for p in inputs]}, seed=0,
                       source={"kind": "outputs", "paths": [str(p) for p in inputs]})
    man["identity"] = identity
    man["items"] = ([{"uid": str(p), "kind": k, "page": names.get(str(p.resolve())), "status": "ok"}
                     for p, k, _ in found if k is not None and any(pg.rel == names[str(p.resolve())] for pg in built)]
                    + [{"uid": f["path"], "status": "failed", "reason": f["reason"]} for f in failures])
    man["summary"] = {"pages": len(built), "failed": len(failures), "bytes": sum(site.sizes.values()),
                      "by_page": {k: int(v) for k, v in sizes.items()}}
    man["outputs"] = {rel: file_record(out / rel, rel) for rel in sorted(site.sizes)}
    return finish_output(out, man)


def failed_lines(man: dict, site) -> list[str]:
    """The one-line reasons of the inputs a site (the folder `site`) could not show."""
    from mvpdata.core.manifest import manifest_records

    return [it["reason"] for it in manifest_records(man, site, "items", columns=["status", "reason"])
            if it.get("status") == "failed"]


