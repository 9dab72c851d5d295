"""A study's figures (PNG, deterministic: the same records give the same bytes): the success of
each row by seed, each seed's runs joined (plot_study), and the COLOSSEUM factors
(plot_colosseum). The tables they draw are mvpdata.experiments.report's."""

from __future__ import annotations

import math
from pathlib import Path

from mvpdata.core.files import write_figure
from mvpdata.experiments import stats
from mvpdata.experiments.report import (
    colosseum_columns,
    colosseum_label,
    colosseum_rates,
    other_evaluations,
    outcomes,
)
from mvpdata.experiments.study import Study


def plot_colosseum(study: Study, records: dict[tuple[str, int], dict], path: str | Path) -> Path | None:
    """A PNG of the COLOSSEUM table: per column (no perturbation, each factor, the mean over
    factors), a bar a row at its mean over seeds, each seed a dot. None when the study has none."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rates = colosseum_rates(study, records, outcomes(records))
    if not rates:
        return None
    cols = colosseum_columns(study, rates)
    rows = [r for r in study.rows if r.label in rates]
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(cols) * max(1, len(rows)) / 1.5), 3.6), dpi=110)
    width = 0.8 / max(1, len(rows))
    for i, r in enumerate(rows):
        for j, c in enumerate(cols):
            vals = [v[c] for v in rates[r.label].values() if c in v and not math.isnan(v[c])]
            if not vals:
                continue
            x = j + (i - (len(rows) - 1) / 2) * width
            ax.bar(x, sum(vals) / len(vals), width * 0.9, color=f"C{i}", label=r.label if j == 0 else None)
            ax.plot([x] * len(vals), vals, ".", color="k", ms=3)
    ax.set_xticks(range(len(cols)))
    ax.set_xticklabels([colosseum_label(c) for c in cols], rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.set_title(f"{study.name}: COLOSSEUM factors (bars: mean over seeds; dots: seeds)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        return write_figure(fig, Path(path))
    finally:
        plt.close(fig)


def seed_paths(study: Study, records: dict[tuple[str, int], dict]) -> dict[int, list[tuple[int, float]]]:
    """{seed: [(row's index in the declaration, success over the seed's episodes, %)]}, the rows
    in declared order, only those with a record for the seed: the points the figure joins, so a
    seed's runs read as one paired line (the rows share the seed's demonstrations)."""
    res = outcomes(records)
    paths: dict[int, list[tuple[int, float]]] = {}
    for i, row in enumerate(study.rows):
        for seed, eps in sorted(res.get(row.label, {}).items()):
            if eps:
                paths.setdefault(seed, []).append((i, 100.0 * sum(eps.values()) / len(eps)))
    return dict(sorted(paths.items()))


def plot_study(study: Study, records: dict[tuple[str, int], dict], path: str | Path) -> Path:
    """A PNG: a bar per row at the mean over seeds, its t-interval, each seed as a dot and a grey
    line joining one seed's runs across the rows (`seed_paths`); with references, beside it every
    task's bars (each row's mean over seeds, each reference's value)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = outcomes(records)
    refs = study.references
    tasks = sorted({k[0] for per in res.values() for ep in per.values() for k in ep} | {t for r in refs for t in r.values})
    others = other_evaluations(study, records)
    if refs:
        fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, max(4.0, 0.32 * len(tasks) + 1.5)), dpi=110,
                                     gridspec_kw={"width_ratios": [1, 2]})
    elif others:
        fig, (ax, cx) = plt.subplots(1, 2, figsize=(max(4.0, 1.2 * len(study.rows)) + 5.0, 3.4), dpi=120,
                                     gridspec_kw={"width_ratios": [1, 1.4]})
    else:
        fig, ax = plt.subplots(figsize=(max(4.0, 1.2 * len(study.rows)), 3.4), dpi=120)
    if others and not refs:
        # The other evaluations as a line a row, the declared `also` order then the measure, so a
        # pilot's checkpoints (eval-1800, ..., the measure at the last step) read as its curve.
        names = list(others) + [f"{study.measure} (the measure)"]
        for i, row in enumerate(study.rows):
            per = [others[n].get(row.label, []) for n in others]
            per.append([v for ep in res.get(row.label, {}).values() for v in ep.values()])
            xs = [k for k, o in enumerate(per) if o]
            if xs:
                cx.plot(xs, [100 * sum(per[k]) / len(per[k]) for k in xs], marker="o", label=row.label,
                        color=plt.get_cmap("tab10")(i % 10))
        cx.set_xticks(range(len(names)), names, rotation=20, ha="right", fontsize=7)
        cx.set_ylim(0, 100)
        cx.set_ylabel("success (%), pooled over seeds")
        cx.set_title("the other evaluations, then the measure", fontsize=9)
        cx.legend(fontsize=7)
    for i, row in enumerate(study.rows):
        got = res.get(row.label)
        if not got:
            continue
        s = stats.summarise({seed: list(ep.values()) for seed, ep in got.items()})
        ax.bar(i, s.mean, color="#8fb3d9", width=0.6)
        if not math.isnan(s.low):
            ax.errorbar(i, s.mean, yerr=[[s.mean - s.low], [s.high - s.mean]], color="k", capsize=4)
        ax.scatter([i] * len(s.per_seed), s.per_seed, color="k", s=12, zorder=3)
    # Paired seeds: a seed's runs share its demonstrations, so the line between them is what a
    # paired test reads (a seed that lifts both rows moves the whole line, not the difference).
    for seed, pts in seed_paths(study, records).items():
        if len(pts) > 1:
            ax.plot([x for x, _ in pts], [y for _, y in pts], color="0.6", lw=0.7, zorder=2)
    for ref in refs:
        if ref.mean is not None:
            ax.axhline(ref.mean, lw=0.8, ls="--", color="0.4")
            ax.text(len(study.rows) - 0.5, ref.mean, f" {ref.label}", fontsize=6, va="bottom", ha="right", color="0.3")
    ax.set_xticks(range(len(study.rows)), [r.label for r in study.rows], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.set_xlim(-0.5, len(study.rows) - 0.5)
    # Two lines: on one the title ran past a narrow figure's edge.
    ax.set_title(f"{study.name}: mean over seeds, 95% t-interval,\nseeds as dots, a line joins a seed's runs", fontsize=9)
    if refs:
        # A series keeps its colour from the study's declaration (rows, then references), not its
        # place among those with records, so a figure's colours do not shift as rows land.
        series = [(i, r.label, {t: 100 * sum(v for ep in res[r.label].values() for k, v in ep.items() if k[0] == t)
                                / max(1, sum(1 for ep in res[r.label].values() for k in ep if k[0] == t))
                                for t in tasks}) for i, r in enumerate(study.rows) if res.get(r.label)]
        series += [(len(study.rows) + i, r.label, r.values) for i, r in enumerate(refs)]
        h = 0.8 / max(1, len(series))
        cmap = plt.get_cmap("tab10")
        for j, (colour, label, vals) in enumerate(series):
            ys = [k + j * h for k in range(len(tasks))]
            bx.barh(ys, [vals.get(t, 0.0) for t in tasks], height=h, color=cmap(colour % 10), label=label)
        bx.set_yticks([k + 0.4 - h / 2 for k in range(len(tasks))], tasks, fontsize=7)
        bx.invert_yaxis()
        bx.set_xlim(0, 100)
        bx.set_xlabel("success (%), rows pooled over seeds")
        # Above the axes, not over them: inside, the legend hid the last tasks' bars.
        bx.legend(fontsize=6, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=4, frameon=False)
    fig.tight_layout()
    try:
        return write_figure(fig, path)
    finally:
        plt.close(fig)
