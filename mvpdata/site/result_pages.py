"""The pages of what training and evaluation leave: a train run folder (its curves and last
values), an eval folder (its success table, episodes and saved rollouts) and a study (its rows,
seeds and records, the loss curves of its runs overlaid). The page builders of stores are in
mvpdata.site.pages, whose helpers these share."""

from __future__ import annotations

import json
from pathlib import Path

from mvpdata.site.html import (
    SiteWriter,
    esc,
    img,
    link,
    markdown,
    pairs,
    plot2d,
    plot_text,
    relative,
    slug,
    table,
    tidy,
)
from mvpdata.site.pages import (
    Page,
    capped_table,
    is_number,
    manifest_of,
    manifest_section,
    objects,
    read_json,
    read_npz,
)


def run_page(path: Path, site: SiteWriter, rel: str, sample: int) -> Page:
    """A train mae / train policy run folder: its pictures (curve, reconstructions, heatmaps), the
    last logged values, the resolved settings and the manifest."""
    man = manifest_of(path)
    stem = Path(rel).stem
    parts = []
    pics = sorted(p for p in path.iterdir() if p.suffix == ".png" and p.is_file() and not p.is_symlink())
    for p in pics:
        copied = site.data(f"img/{stem}/{slug(p.name)}", p.read_bytes())
        parts.append(img(relative(copied, rel), p.stem, caption=p.name))
    log = path / "log.jsonl"
    curve = False
    if log.is_file():
        last, val = None, None
        steps, losses, vsteps, vlosses = [], [], [], []
        for line in log.read_text().splitlines():
            try:
                row = json.loads(line)
            except ValueError:
                continue
            if not isinstance(row, dict):  # not a line train wrote: skipped, as a line that is not JSON
                continue
            if "val_loss" in row:
                val = row
                if is_number(row.get("step")) and is_number(row["val_loss"]):
                    vsteps.append(row["step"])
                    vlosses.append(float(f"{row['val_loss']:.5g}"))
            elif "loss" in row:
                last = row
                if is_number(row.get("step")) and is_number(row["loss"]):
                    steps.append(row["step"])
                    losses.append(float(f"{row['loss']:.5g}"))
        if steps:
            traces = [{"x": steps, "y": losses, "name": "training loss", "mode": "lines+markers" if len(steps) < 30
                       else "lines"}]
            if vsteps:
                traces.append({"x": vsteps, "y": vlosses, "name": "validation loss", "mode": "lines+markers"})
            positive = all(v > 0 for v in losses + vlosses)
            parts.insert(0, plot2d(f"curve-{stem}", traces, "loss by step (hover for values, drag to zoom)",
                                   x_title="step", y_log=positive and len(steps) > 2))
            curve = True
        if last is not None:
            parts.append("<h2>Last logged step</h2>" + pairs({k: v for k, v in last.items() if k != "terms"}))
            if isinstance(last.get("terms"), dict) and last["terms"]:
                parts.append(pairs(last["terms"]))
        if val is not None:
            v = val["val_loss"]
            shown = f"{v:.4g}" if is_number(v) else str(v)
            parts.append(f"<p>validation loss {esc(shown)} at step {esc(val.get('step'))}.</p>")
    parts.append(manifest_section(man))
    stage = (man or {}).get("stage", "run")
    steps = ((man or {}).get("summary") or {}).get("steps")
    return Page(rel, f"{stage} {path.name}", "run", f"{stage}" + (f", {steps} steps" if steps else ""), "".join(parts),
                plotly=curve)


def eval_page(path: Path, site: SiteWriter, rel: str, sample: int) -> Page:
    """An eval folder: the success table per task, every episode (outcome, steps, error), and the
    camera frames of the episodes eval saved (`eval --save-frames N`), failures first, each of the
    first `sample` with a page of its own where eval saved its record (a player: site/episode.py)."""
    from mvpdata.site.episode import rollout_body

    man = manifest_of(path)
    res = read_json(path / "results.json", dict, "eval's results")
    table_ = res.get("table")
    if not isinstance(table_, dict) or not all(isinstance(r, dict) for r in table_.values()):
        raise ValueError(f"{path}/results.json: table must be a JSON object of per-task objects")
    eps = objects(res.get("episodes"), f"{path}/results.json: episodes")
    stem = Path(rel).stem
    parts = ["<h2>Success per task</h2>" + table(
        ["task", "episodes", "successes", "success rate (%)"],
        [[k, r["episodes"], r["successes"], r["success_rate"]] for k, r in table_.items()])]
    # the success per task as bars that say their value (a task at 0% is a labelled empty bar, not a
    # chart that looks broken); eval's success.png stays in its folder
    tasks = [(plot_text(k), r) for k, r in table_.items()
             if is_number(r.get("success_rate"))]
    if tasks:
        bars = [{"type": "bar", "x": [k for k, _ in tasks], "y": [round(float(r["success_rate"]), 1) for _, r in tasks],
                 "text": [f"{r.get('successes')}/{r.get('episodes')} ({float(r['success_rate']):.0f}%)" for _, r in tasks],
                 "textposition": "outside", "name": "success rate (%)", "marker": {"color": "#4c78a8"},
                 "cliponaxis": False}]
        parts.append(plot2d(f"success-{stem}", bars, "success rate per task (%)", y_range=(0, 112)))
        plots = True
    else:
        plots = False
    frames = path / "frames"
    if frames.is_dir() and not frames.is_symlink():
        saved = sorted(p for p in frames.iterdir() if p.suffix == ".png" and p.is_file() and not p.is_symlink())
        outcome = {f"{e['task']}-{e['seed']}": e for e in eps}
        saved.sort(key=lambda p: (bool(outcome.get(p.stem, {}).get("success")), p.name))  # failures first
        shown = []
        for p in saved[:max(sample, 0)]:
            copied = site.data(f"img/{stem}/frames-{slug(p.name)}", p.read_bytes())
            e = outcome.get(p.stem, {})
            caption = (f"{e.get('task', p.stem)} seed {e.get('seed', '?')}: {'success' if e.get('success') else 'failed'} "
                       f"in {e.get('steps', '?')} steps" + (f" ({tidy(e['error'])})" if e.get("error") else ""))
            record = p.with_suffix(".npz")
            page_link = ""
            if record.is_file() and not record.is_symlink():
                sub = f"pages/{stem}/rollout-{slug(p.stem)}.html"
                try:
                    body = rollout_body(read_npz(record), p.stem, site, sub, stem)
                except (ValueError, KeyError, IndexError, TypeError) as exc:  # this record is not shown; the rest are
                    why = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
                    page_link = f"<p class=failed>{esc(record.name)}: cannot be played ({esc(why)})</p>"
                else:
                    site.page(sub, f"rollout {p.stem}", "rollout", body, plotly=True,
                              parent=(relative(rel, sub), f"evaluation {path.name}"))
                    page_link = "<p>" + link(relative(sub, rel), f"play {p.stem}: every camera, the policy's views "
                                             "and heatmaps") + "</p>"
            shown.append(img(relative(copied, rel), p.stem, caption=caption) + page_link)
        parts.append(f"<h2>Rollouts ({len(shown)} of {len(saved)} saved; failures first)</h2>" + "".join(shown))
    parts.append("<h2>Episodes</h2>" + capped_table(
        ["task", "variation", "seed", "split", "success", "steps", "error"],
        [[e["task"], e["variation"], str(e["seed"]), e.get("split"), "yes" if e["success"] else "no", e["steps"],
          tidy(e.get("error") or "")] for e in eps], ["ok" if e["success"] else "failed" for e in eps], what="episodes"))
    parts.append(manifest_section(man))
    mean = table_.get("mean", {})
    rate = mean.get("success_rate", 0)
    rate = f"{rate:.1f}" if isinstance(rate, (int, float)) and not isinstance(rate, bool) else str(rate)
    return Page(rel, f"evaluation {path.name}", "eval", f"{mean.get('successes', 0)}/{mean.get('episodes', 0)} episodes "
                f"succeeded ({rate}% mean over tasks)", "".join(parts), plotly=plots)


def study_page(path: Path, site: SiteWriter, rel: str, sample: int, pages: dict[str, str]) -> Page:
    """A study: the report's tables from its records, its figure, and each row and seed linked to a
    copy of its record and, where the run's outputs are also in the site, to their pages.
    pages: resolved input path -> its page (relative to the site)."""
    from mvpdata.experiments.figures import plot_study
    from mvpdata.experiments.records import load_records
    from mvpdata.experiments.report import report_markdown
    from mvpdata.experiments.study import load_study

    st = load_study(path)
    records = load_records(st)
    stem = Path(rel).stem
    parts = [markdown(report_markdown(st))]  # the report's first line is the study's name and about
    if records:
        fig_rel = f"img/{stem}/{slug(st.name)}.png"
        plot_study(st, records, site.place(fig_rel))
        site.added(fig_rel)
        parts.append(img(relative(fig_rel, rel), f"{st.name}: per row and task"))
    rows = []
    for row, seed in st.runs():
        rec = records.get((row.label, seed))
        if rec is None:
            rows.append([row.label, seed, "not run", "", ""])
            continue
        copy = site.text(f"records/{slug(st.name)}/{slug(row.label)}/seed-{seed}.json", json.dumps(rec, indent=1))
        m = rec.get("measure", {})
        runs = []
        for name, s in (rec.get("settings") or {}).items():
            out = (s.get("options") or {}).get("out")
            if isinstance(out, str):
                target = pages.get(str(Path(out).resolve()))
                runs.append(link(relative(target, rel), name) if target else f"{esc(name)}: <span class=muted>"
                            f"{esc(out)}</span>")
        eps = m.get("episodes") or []
        ok = sum(bool(e.get("success")) for e in eps)
        rows.append([row.label, seed, f"{ok}/{len(eps)}", ("html", link(relative(copy, rel), "record")),
                     ("html", ", ".join(runs))])
    parts.append("<h2>Runs</h2>" + table(["row", "seed", "successes", "record", "stages (a link where in this site)"], rows))
    curves = _study_curves(st, records, stem)
    parts.append(curves or "<p class=muted>No training curves: none of the records' run folders is on this disk (their "
                 "log.jsonl is what the curves are drawn from).</p>")
    done = sum(1 for r in rows if r[2] != "not run")
    return Page(rel, f"study {st.name}", "study", f"{done} of {len(rows)} declared runs recorded", "".join(parts),
                plotly=bool(curves))


def _log_curve(folder: Path) -> tuple[list, list]:
    """(steps, losses) of a run folder's log.jsonl (read through no link); empty where it has none."""
    from mvpdata.core.files import read_plain

    log = folder / "log.jsonl"
    if not log.is_file() or log.is_symlink():
        return [], []
    steps, losses = [], []
    for line in read_plain(log).decode("utf-8", "replace").splitlines():
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict) and "val_loss" not in row and is_number(row.get("step")) and is_number(row.get("loss")):
            steps.append(row["step"])
            losses.append(float(f"{row['loss']:.5g}"))
    return steps, losses


def _study_curves(st, records: dict, stem: str) -> str:
    """Each training stage's loss curves, every recorded run overlaid (a colour a row, a line a
    seed; click a row in the legend to hide it), from the run folders the records name where they
    are on this disk. -> HTML ('' where none is)."""
    palette = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")
    by_stage: dict[str, list[dict]] = {}
    labels = [r.label for r in st.rows]
    for (label, seed), rec in sorted(records.items(), key=lambda kv: (labels.index(kv[0][0]) if kv[0][0] in labels
                                                                      else len(labels), kv[0][1])):
        for name, s in (rec.get("settings") or {}).items():
            out = (s.get("options") or {}).get("out") if isinstance(s, dict) else None
            if not isinstance(out, str):
                continue
            steps, losses = _log_curve(Path(out))
            if not steps:
                continue
            colour = palette[(labels.index(label) if label in labels else 0) % len(palette)]
            traces = by_stage.setdefault(name, [])
            shown = plot_text(label)  # a row's label, from the study file, stays text in plotly
            first = not any(t["legendgroup"] == shown for t in traces)
            traces.append({"x": steps, "y": losses, "name": f"{shown} seed {seed}", "mode": "lines",
                           "legendgroup": shown, "showlegend": first, "line": {"color": colour, "width": 1}})
    if not by_stage:
        return ""
    return "<h2>Training curves</h2>" + "".join(
        plot2d(f"curves-{slug(stem)}-{slug(name)}", traces, f"{name}: training loss by step, every run (a colour a row)",
               x_title="step", y_log=all(y > 0 for t in traces for y in t["y"]))
        for name, traces in by_stage.items())
