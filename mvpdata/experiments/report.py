"""`mvpdata report`: a study's tables, from its committed records alone (its figures: experiments.figures).

The tables are markdown, deterministic (the same records give the same bytes), so that
docs/results/<study>.md can hold them between markers and a test can hold the page to the records:

    <!-- report studies/NAME.toml -->
    ...what report_markdown prints...
    <!-- end report -->
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from mvpdata.core.files import atomic_write
from mvpdata.experiments import stats
from mvpdata.experiments.records import load_records, record_current
from mvpdata.experiments.study import Study

BEGIN = "<!-- report {path} -->"
END = "<!-- end report -->"


def md(text) -> str:
    """A table cell of data (a row label, a task or stage name): its '|' escaped and its lines
    joined, so that the value cannot end the cell or the row it stands in."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\r", " ").replace("\n", " ")


def _pct(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{x:.1f}"


def _interval(lo: float, hi: float) -> str:
    return "n/a" if math.isnan(lo) else f"{lo:.1f} to {hi:.1f}"


def _p(p: float) -> str:
    if math.isnan(p):
        return "n/a"
    return "<0.001" if p < 0.001 else f"{p:.3f}"


def outcomes(records: dict[tuple[str, int], dict]) -> dict[str, dict[int, dict]]:
    """{row: {seed: {(task, variation, simulator seed): success}}} of a study's records."""
    out: dict[str, dict[int, dict]] = {}
    for (row, seed), rec in records.items():
        eps = {(e["task"], e["variation"], e["seed"]): bool(e["success"]) for e in rec["measure"]["episodes"]}
        out.setdefault(row, {})[seed] = eps
    return out


def study_tables(study: Study, records: dict[tuple[str, int], dict], current: dict[tuple[str, int], str] | None = None) -> str:
    """The markdown of a study's report. current: {(row, seed): settings hash the study resolves
    to now}; a record made with other settings, or judged under another suite version, is stale:
    listed, and left out of every table and test."""
    stale: list[str] = []
    if current is not None:
        kept = {}
        for (row, s), rec in sorted(records.items()):
            if not record_current(rec, current.get((row, s))):
                stale.append(f"{row} seed {s}")
            else:
                kept[(row, s)] = rec
        records = kept
    res = outcomes(records)
    lines = [f"**{study.name}** ({study.path.as_posix()}): {study.about}".rstrip(": "), ""]
    lines += ["| row | seeds | success per seed (%) | mean (%) | 95% t-interval over seeds | pooled, Wilson 95% | episodes |",
              "|---|---|---|---|---|---|---|"]
    summaries = {}
    for row in study.rows:
        got = res.get(row.label, {})
        if not got:
            lines.append(f"| {md(row.label)} | 0 of {len(row.seeds)} | not run | | | | |")
            continue
        s = stats.summarise({seed: list(ep.values()) for seed, ep in got.items()})
        summaries[row.label] = s
        per = ", ".join(f"{v:.1f}" for v in s.per_seed)
        lines.append(f"| {md(row.label)} | {len(s.seeds)} of {len(row.seeds)} | {per} | {_pct(s.mean)} | "
                     f"{_interval(s.low, s.high)} | {100 * s.successes / s.episodes:.1f} "
                     f"({s.wilson_low:.1f} to {s.wilson_high:.1f}) | {s.episodes} |")
    lines += _per_task(study, res)
    for mark, heading, columns in ABLATIONS:
        lines += _ablation(study, records, res, mark, heading, columns)
    lines += _other_evaluations(study, records, res)
    done = [c for c in study.contrasts if set(res.get(c.a, {})) & set(res.get(c.b, {}))]
    results = {c.label: stats.contrast(res[c.a], res[c.b]) for c in done}
    perm = stats.holm([results[c.label].permutation_p if c in done else math.nan for c in study.contrasts])
    lines += _colosseum(study, records, res, perm[0] if perm else math.nan)
    if study.contrasts:
        mcn = stats.holm([results[c.label].mcnemar_p if c in done else math.nan for c in study.contrasts])
        primary = "seed-level sign-flip permutation" if study.primary == "seeds" else "stratified exact McNemar"
        lines += ["", f"Contrasts (declared before the runs; primary test: {primary}; p Holm-adjusted over the "
                  f"{len(study.contrasts)} contrasts):", "",
                  "| contrast | paired seeds | difference of means (points) | 95% t-interval | "
                  "permutation p (Holm) | episodes gained / lost | McNemar p (Holm) | per seed: gained / lost, p |",
                  "|---|---|---|---|---|---|---|---|"]
        for i, c in enumerate(study.contrasts):
            if c not in done:
                lines.append(f"| {md(c.label)} | 0 | not run | | | | | |")
                continue
            r = results[c.label]
            per = "; ".join(f"s{s}: {g}/{ls}, {_p(p)}" for s, (g, ls, p) in zip(r.seeds, r.per_seed))
            lines.append(f"| {md(c.label)} | {len(r.seeds)} | {r.mean:+.1f} | {_interval(r.low, r.high)} | "
                         f"{_p(r.permutation_p)} ({_p(perm[i])}) | {r.gained} / {r.lost} | "
                         f"{_p(r.mcnemar_p)} ({_p(mcn[i])}) | {per} |")
    missing: dict[str, list[str]] = {}
    for r, s in study.runs():
        if (r.label, s) not in records and f"{r.label} seed {s}" not in stale:
            missing.setdefault(r.label, []).append(str(s))
    if missing:
        n = sum(len(v) for v in missing.values())
        lines += ["", f"Not yet run ({n} of {len(study.runs())} runs): "
                  + "; ".join(f"{row} seed{'s' if len(v) > 1 else ''} {', '.join(v)}" for row, v in missing.items()) + "."]
    if stale:
        lines += ["", "Stale, left out of the tables (made with other settings than the study now resolves to, or "
                  "judged under another version of the task suite; `mvpdata study --rebuild-changed` redoes what "
                  "changed): " + ", ".join(stale) + "."]
    return "\n".join(lines) + "\n"


def _cell(outcomes: list[list[bool]]) -> str:
    """A task's cell: the mean over seeds of its success, and the Wilson interval of its pooled episodes."""
    rates = [100 * sum(o) / len(o) for o in outcomes if o]
    if not rates:
        return ""
    k, n = sum(sum(o) for o in outcomes), sum(len(o) for o in outcomes)
    lo, hi = stats.wilson(k, n)
    return f"{sum(rates) / len(rates):.1f} ({100 * lo:.0f}-{100 * hi:.0f})"


def _per_task(study: Study, res: dict[str, dict[int, dict]]) -> list[str]:
    """Per task (one line each), every row's mean over seeds with the Wilson interval of its pooled
    episodes, beside the study's references; the last line the mean over tasks."""
    refs = study.references
    measured = {k[0] for per_row in res.values() for ep in per_row.values() for k in ep}
    tasks = sorted(measured | {t for ref in refs for t in ref.values})
    if not tasks:
        return []
    rows = [r for r in study.rows if res.get(r.label)]
    lines = ["", "Per task: the mean over seeds (%), in brackets the Wilson 95% interval of the pooled episodes"
             + ("; beside them " + ", ".join(f"{r.label} ({r.source})" if r.source else r.label for r in refs)
                if refs else "") + ":", "",
             "| task | " + " | ".join([md(r.label) for r in rows] + [md(r.label) for r in refs]) + " |",
             "|---|" + "---|" * (len(rows) + len(refs))]
    for t in tasks:
        cells = [_cell([[v for k, v in ep.items() if k[0] == t] for ep in res[r.label].values()]) for r in rows]
        cells += [_pct(ref.values[t]) if t in ref.values else "" for ref in refs]
        lines.append(f"| {md(t)} | " + " | ".join(cells) + " |")
    means = []
    for r in rows:  # a seed's mean over the tasks it was measured on
        per_seed = []
        for ep in res[r.label].values():
            rates = [100 * sum(v for k, v in ep.items() if k[0] == t) / n for t in tasks
                     if (n := sum(1 for k in ep if k[0] == t))]
            per_seed.append(sum(rates) / len(rates))
        means.append(f"{sum(per_seed) / len(per_seed):.1f}")
    for ref in refs:
        known = [ref.values[t] for t in tasks if t in ref.values]
        means.append(_pct(ref.mean) if ref.mean is not None else (f"{sum(known) / len(known):.1f}" if known else ""))
    lines.append("| mean over tasks | " + " | ".join(means) + " |")
    return lines


#: The `also` ablations the report sets beside the measure on the same episodes: what marks an
#: also stage's outcomes as one (a key of its record part and the value), the table's heading and
#: its columns' names.
ABLATIONS = (
    (("instruction", "swapped"), "Grounding: success (%) on the same episodes told their own instruction, then another "
     "variation's (`eval --instruction swapped`), pooled over seeds; a policy that follows the words falls to 0 when "
     "told another's, one that ignores them stays where it was:", "own, swapped"),
    (("time", "zero"), "The time input: success (%) on the same episodes with the time input as trained, then held at 0 "
     "(`eval --time zero`), pooled over seeds; a policy that reads when to grasp off the keyframe index falls when it "
     "cannot:", "own, time 0"),
)


def _ablation(study: Study, records: dict[tuple[str, int], dict], res: dict[str, dict[int, dict]], mark: tuple,
              heading: str, columns: str) -> list[str]:
    """For the `also` stages marked `mark` (ABLATIONS): per task and row, success on those
    episodes as measured (the measure's outcome) and under the ablation, pooled over seeds."""
    key, value = mark
    swapped: dict[str, dict[int, dict]] = {}
    for (row, seed), rec in records.items():
        for part in (rec.get("also") or {}).values():
            if part.get(key) == value:
                swapped.setdefault(row, {})[seed] = {(e["task"], e["variation"], e["seed"]): bool(e["success"])
                                                     for e in part["episodes"]}
    if not swapped:
        return []
    rows = [r for r in study.rows if r.label in swapped]
    tasks = sorted({k[0] for per in swapped.values() for ep in per.values() for k in ep})
    lines = ["", heading, "",
             "| task | " + " | ".join(f"{md(r.label)}: {columns}" for r in rows) + " |", "|---|" + "---|" * len(rows)]
    totals = {r.label: [0, 0, 0] for r in rows}
    for t in tasks:
        cells = []
        for r in rows:
            own = sw = n = 0
            for seed, ep in swapped[r.label].items():
                mine = res.get(r.label, {}).get(seed, {})
                for k, v in ep.items():
                    if k[0] == t and k in mine:
                        own, sw, n = own + mine[k], sw + v, n + 1
            tot = totals[r.label]
            tot[0], tot[1], tot[2] = tot[0] + own, tot[1] + sw, tot[2] + n
            cells.append(f"{100 * own / n:.0f}, {100 * sw / n:.0f} (n={n})" if n else "")
        lines.append(f"| {md(t)} | " + " | ".join(cells) + " |")
    lines.append("| all | " + " | ".join(f"{100 * a / n:.1f}, {100 * b / n:.1f} (n={n})" if n else ""
                                          for a, b, n in totals.values()) + " |")
    return lines


def other_evaluations(study: Study, records: dict[tuple[str, int], dict]) -> dict[str, dict[str, list[bool]]]:
    """{stage: {row: outcomes pooled over the seeds that have it}} for the `also` stages no ablation
    marks (a policy kept at another step, a perturbed scene, another split), the study's declared
    `also` order first, then any other a record holds, by name."""
    marks = [mark for mark, _, _ in ABLATIONS]
    found: dict[str, dict[str, list[bool]]] = {}
    for (row, _seed), rec in sorted(records.items()):
        for name, part in (rec.get("also") or {}).items():
            if any(part.get(k) == v for k, v in marks):
                continue
            found.setdefault(name, {}).setdefault(row, []).extend(bool(e["success"]) for e in part["episodes"])
    return {name: found[name] for name in [a for a in study.also if a in found] + sorted(set(found) - set(study.also))}


def _other_evaluations(study: Study, records: dict[tuple[str, int], dict], res: dict[str, dict[int, dict]]) -> list[str]:
    """The other evaluations (other_evaluations): a line each under the measure's own, a column a
    row, success pooled over the seeds that have it, so a learning curve or a robustness table
    reads down one column."""
    found = other_evaluations(study, records)
    if not found:
        return []
    rows = [r for r in study.rows if any(r.label in per for per in found.values())]
    lines = ["", "Other evaluations (the study's `also` stages), success pooled over seeds (%, successes of "
             "episodes), the measure's own first:", "",
             "| stage | " + " | ".join(md(r.label) for r in rows) + " |", "|---|" + "---|" * len(rows)]

    def cell(outcomes: list[bool]) -> str:
        return f"{100 * sum(outcomes) / len(outcomes):.1f} ({sum(outcomes)} of {len(outcomes)})" if outcomes else ""

    lines.append(f"| {md(study.measure)} (the measure) | "
                 + " | ".join(cell([v for ep in res.get(r.label, {}).values() for v in ep.values()]) for r in rows) + " |")
    for name, per in found.items():
        lines.append(f"| {md(name)} | " + " | ".join(cell(per.get(r.label, [])) for r in rows) + " |")
    return lines


def colosseum_rates(study: Study, records: dict[tuple[str, int], dict],
                    res: dict[str, dict[int, dict]]) -> dict[str, dict[int, dict[str, float]]]:
    """{row: {seed: {column: success %}}} of the study's COLOSSEUM stages (`also` stages whose
    record part, or whose settings in the record, name a `perturb` factor), in the declared order: "none" (the measure's own outcomes on
    the episodes those stages ran: the same task, variation and simulator seed unperturbed), each
    factor stage, and "mean" (the mean over the factor stages of a seed)."""
    out: dict[str, dict[int, dict[str, float]]] = {}
    for (row, seed), rec in sorted(records.items()):
        settings = rec.get("settings") or {}

        def factor(name: str, part: dict):  # the record part's, else the stage's own setting
            opts = (settings.get(name) or {}).get("options") or {}
            return part.get("perturb") or (opts.get("perturb") if isinstance(opts, dict) else None)

        parts = {name: part for name, part in (rec.get("also") or {}).items() if factor(name, part)}
        if not parts:
            continue
        order = [a for a in study.also if a in parts] + sorted(set(parts) - set(study.also))
        own = res.get(row, {}).get(seed, {})
        keys = {(e["task"], e["variation"], e["seed"]) for p in parts.values() for e in p["episodes"]}
        base = [own[k] for k in keys if k in own]
        rates = {"none": 100.0 * sum(base) / len(base) if base else math.nan}
        for name in order:
            eps = [bool(e["success"]) for e in parts[name]["episodes"]]
            rates[name] = 100.0 * sum(eps) / len(eps) if eps else math.nan
        factors = [rates[n] for n in order if not math.isnan(rates[n])]
        rates["mean"] = sum(factors) / len(factors) if factors else math.nan
        out.setdefault(row, {})[seed] = rates
    return out


def colosseum_columns(study: Study, rates: dict[str, dict[int, dict[str, float]]]) -> list[str]:
    """The COLOSSEUM table's columns: "none", the factor stages in the study's `also` order (then
    any other a record holds, by name), "mean"."""
    found = {c for per in rates.values() for r in per.values() for c in r} - {"none", "mean"}
    return ["none"] + [a for a in study.also if a in found] + sorted(found - set(study.also)) + ["mean"]


def colosseum_label(column: str) -> str:
    return {"none": "no perturbation", "mean": "mean over factors"}.get(column, column.removeprefix("eval-c-"))


def _colosseum(study: Study, records: dict[tuple[str, int], dict], res: dict[str, dict[int, dict]],
               primary_p: float) -> list[str]:
    """COLOSSEUM's robustness table in the paper's shape: a line a row, a column a factor (mean
    over seeds of each seed's success on that stage's episodes), the no-perturbation column
    beside; then the declared fixed-sequence test of the first contrast on each seed's mean over
    the factors, tested only where that contrast's own test (primary_p, as the contrasts table
    gives it) is rejected at 0.05."""
    rates = colosseum_rates(study, records, res)
    if not rates:
        return []
    cols = colosseum_columns(study, rates)
    rows = [r for r in study.rows if r.label in rates]
    lines = ["", "COLOSSEUM (the paper's robustness figure): success (%) on the same episodes unperturbed and under "
             "each factor, mean over seeds (the number of seeds in brackets):", "",
             "| row | " + " | ".join(md(colosseum_label(c)) for c in cols) + " |", "|---|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for c in cols:
            vals = [v[c] for v in rates[r.label].values() if c in v and not math.isnan(v[c])]
            cells.append(f"{sum(vals) / len(vals):.1f} ({len(vals)})" if vals else "")
        lines.append(f"| {md(r.label)} | " + " | ".join(cells) + " |")
    if study.contrasts:
        c = study.contrasts[0]
        a, b = rates.get(c.a, {}), rates.get(c.b, {})
        seeds = sorted(s for s in set(a) & set(b) if not math.isnan(a[s]["mean"]) and not math.isnan(b[s]["mean"]))
        if seeds:
            diffs = [a[s]["mean"] - b[s]["mean"] for s in seeds]
            if not math.isnan(primary_p) and primary_p <= 0.05:
                verdict = (f"sign-flip p = {_p(stats.sign_flip_p(diffs))} (tested: the first contrast was rejected, "
                           f"p = {_p(primary_p)})")
            else:
                verdict = (f"not tested: the fixed sequence stops at the first contrast (p = {_p(primary_p)}); "
                           "the difference is description")
            lines += ["", f"Fixed sequence, second: {md(c.label)} on each seed's mean over the factors, "
                      f"{len(seeds)} paired seeds, difference of means {sum(diffs) / len(diffs):+.1f} points; {verdict}."]
    return lines


def report_markdown(study: Study, commands=None) -> str:
    """The study's tables from its records; with commands (the click group), records whose
    settings differ from what the study resolves to now are marked stale."""
    records = load_records(study)
    current = None
    if commands is not None:
        from mvpdata.experiments.study import resolve_run

        current = {(r.label, s): resolve_run(study, r, s, commands).settings_sha256() for r, s in study.runs()}
    return study_tables(study, records, current)


def embedded(page: str, study_path: str | Path, where: str | Path = "the page") -> str | None:
    """The block of a page between a study's report markers (None if the page has none). A page
    with two blocks of one study is an error: one would be updated and the other left behind."""
    begin = BEGIN.format(path=Path(study_path).as_posix())
    if page.count(begin) > 1:
        raise ValueError(f"{where}: has {page.count(begin)} '{begin}' blocks; keep one")
    m = re.search(re.escape(begin) + r"\n(.*?)" + re.escape(END), page, flags=re.S)
    return None if m is None else m.group(1)


def write_into(page_path: str | Path, study_path: str | Path, text: str) -> bool:
    """Replace the block of a study's report in a page; True if it changed. A page that is a link
    is refused (a rename would replace the link and leave the page it points to as it was), and
    so are tables holding a report marker (from a study's about or labels): the page would grow
    at every write."""
    page_path = Path(page_path)
    if page_path.is_symlink():
        raise ValueError(f"{page_path}: is a symbolic link; give --write-into the page itself "
                         f"({page_path.resolve()})")
    if END in text or "<!-- report " in text:
        raise ValueError(f"{study_path}: its text holds a report marker ('{END}' or '<!-- report'); "
                         "remove it from the study's about or labels")
    page = page_path.read_text()
    begin = BEGIN.format(path=Path(study_path).as_posix())
    old = embedded(page, study_path, page_path)
    if old is None:
        raise ValueError(f"{page_path}: has no '{begin}' ... '{END}' block for {study_path}")
    if old == text:
        return False
    atomic_write(page_path, page.replace(begin + "\n" + old + END, begin + "\n" + text + END))
    return True
