"""The paper's comparison and COLOSSEUM's robustness table from eval folders (docs/results.md).

    mvpdata analyze evals ROW=EVAL_DIR ... [--perturbed] [--png docs/img/compare.png]

Each ROW=EVAL_DIR is one row (an `eval` out folder with results.json). Prints a markdown table:
per-task successes, the mean over every evaluated episode with its Wilson 95% interval, and how
many failed episodes never once closed the gripper (the collapse docs/results.md describes).
ROW=DIR1,DIR2,... pools the evaluations of several training seeds of one row: the table sums
their episodes and adds a column with each seed's own mean, since between seeds the success can
move far more than a Wilson interval over the pooled episodes says (a DIR may be a glob:
"runs/eval-x-seed*" takes every seed folder of scripts/slurm/seeds.sbatch, in seed order, and
leaves out the perturbed evaluations beside them); --png then draws each
seed's mean (a dot) and the pooled mean with its interval (a bar) per row. The last column
compares each row with the first: the difference of the means over seeds in points, the exact
McNemar test on the episodes both rows ran (seed i against seed i, stratified over the seeds),
and, where both rows have two or more seeds, the two-sided p of an exact permutation test over
the seeds' means ("seeds": of all the ways to split the two rows' seeds into groups of their
sizes, the share whose means differ at least as much; over a few seeds it cannot go below
2 / C(n, k), 0.1 for 3 seeds against 3). A study's rows are better reported by `mvpdata report`,
which pairs the seeds by their declared reseeding; this command reads loose eval folders. With
--perturbed, each ROW's factors are read from EVAL_DIR-<factor> beside it (the comparison
pipelines' eval-<factor> stages) and the table gives, per factor, the success over those
episodes and its change against the same seeds unperturbed (the first episodes of EVAL_DIR),
with the episodes the factor lost (solved unperturbed, failed perturbed) and gained and the
two-sided exact McNemar p over those pairs (the same scenes with and without the factor, so a
paired test); a second table sets each row against the first on the same episodes, unperturbed,
per factor and over the factors pooled (solved by one row only, by the other only, McNemar p);
--png draws the first. With --curves PNG, each ROW=RUN_DIR is a train policy run folder instead, and
the rows' training losses (log.jsonl) are drawn on one plot, with each one's loss at its last
step printed. With --by-variation, the table gives each row's successes per task and variation
(its instruction's target), pooled over the row's seeds; --demos STORE adds to each column's
head how many successful training demonstrations of that variation the store holds.
"""

from __future__ import annotations

import glob
import json
import re
import textwrap
from pathlib import Path

from mvpdata.core.files import write_figure

FACTORS = ("mo_color", "table_texture", "distractor", "camera_pose", "all_mixed")


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of k successes in n trials, as percentages (mvpdata.experiments.stats.wilson)."""
    from mvpdata.experiments.stats import wilson as interval

    if n == 0:
        return 0.0, 0.0
    lo, hi = interval(k, n, z)
    return 100 * lo, 100 * hi


def episodes(folder: Path) -> list[dict]:
    """The episodes of one eval folder (results.jsonl, one JSON per line)."""
    path = folder / "results.jsonl"
    if not path.is_file():
        raise ValueError(f"{folder}: no results.jsonl (has its eval run?)")
    out = []
    for i, line in enumerate(path.read_text().splitlines()):
        if not line.strip():
            continue
        try:
            e = json.loads(line)
        except ValueError as exc:
            raise ValueError(f"{path}: line {i + 1} is not JSON ({exc})") from None
        if not (isinstance(e, dict) and isinstance(e.get("task"), str) and isinstance(e.get("success"), bool)
                and isinstance(e.get("seed"), int)):
            raise ValueError(f"{path}: line {i + 1} is not an episode (a table with task, seed and a true/false "
                             "success)")
        out.append(e)
    if not out:
        raise ValueError(f"{path}: holds no episodes")
    return out


def folders(spec: str) -> list[Path]:
    """The eval folders of one row: "DIR1,DIR2,..." with any DIR a glob (matches in natural order,
    seed2 before seed10, the perturbed evaluations DIR-<factor> left out; each once)."""
    out: list[Path] = []
    for part in spec.split(","):
        if not any(c in part for c in "*?["):
            out.append(Path(part))
            continue
        hits = [h for h in glob.glob(part) if not h.endswith(tuple(f"-{f}" for f in FACTORS))]
        if not hits:
            raise ValueError(f"{part}: matches no folder")
        out += [Path(h) for h in sorted(hits, key=lambda h: [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", h)])]
    seen: set[str] = set()
    return [d for d in out if not (str(d) in seen or seen.add(str(d)))]


GRIP_OPEN = 7  # index of "gripper open" in an action (mvpdata/ops/actions.py: position, quaternion, open, ignore collisions)


def never_closed(eps: list[dict]) -> str:
    """Of the failed episodes, those in which the policy never once closed the gripper (the
    collapse of docs/log/2026-12-18-06-paper-comparison-2400-steps.md): "k of n failures"; "-" when the episodes
    hold no actions."""
    failed = [e for e in eps if not e["success"]]
    if any("actions" not in e for e in failed):
        return "-"
    k = sum(bool(e["actions"]) and all(a[GRIP_OPEN] > 0.5 for a in e["actions"]) for e in failed)
    return f"{k} of {len(failed)}"


def rate(eps: list[dict]) -> str:
    k, n = sum(bool(e["success"]) for e in eps), len(eps)
    lo, hi = wilson(k, n)
    return f"{k}/{n} = {100 * k / n:.1f}% ({lo:.1f}-{hi:.1f}%)"


def fmt_p(p: float) -> str:
    return "p < 0.001" if p < 0.001 else f"p = {p:.3f}" if p < 0.01 else f"p = {p:.2f}"


def seed_permutation_p(a: list[float], b: list[float]) -> float:
    """Two-sided exact permutation p of the difference between the means of a and b."""
    from itertools import combinations

    pool, k = a + b, len(a)
    obs = abs(sum(a) / len(a) - sum(b) / len(b))
    splits = list(combinations(range(len(pool)), k))
    hits = 0
    for s in splits:
        x = [pool[i] for i in s]
        y = [pool[i] for i in range(len(pool)) if i not in s]
        hits += abs(sum(x) / len(x) - sum(y) / len(y)) >= obs - 1e-12
    return hits / len(splits)


def mcnemar_p(lost: int, gained: int) -> float:
    """Two-sided exact McNemar p of paired outcomes (mvpdata.experiments.stats.mcnemar_exact)."""
    from mvpdata.experiments.stats import mcnemar_exact

    return mcnemar_exact(lost, gained)


def versus(per: list[list[dict]], ref_per: list[list[dict]]) -> str:
    """A row against the first: per and ref_per hold each seed's episodes. The difference of the
    means over seeds, in points; the exact McNemar test on the episodes both ran (seed i of one
    row against seed i of the other, the same task and simulator seed: the rows' evaluations are
    paired), stratified over the seeds by summing their discordant pairs; and with two or more
    seeds on each side, the exact permutation test over the seeds' means. No unpaired test over
    pooled episodes: it would ignore both the pairing and the spread between training seeds."""
    from mvpdata.experiments.stats import mcnemar_exact

    def mean(runs):
        return sum(sum(bool(e["success"]) for e in run) / len(run) for run in runs) / len(runs)

    diff = mean(per) - mean(ref_per)
    gained = lost = 0
    for run, ref in zip(per, ref_per):
        mine = {(e["task"], e["seed"]): bool(e["success"]) for e in run}
        theirs = {(e["task"], e["seed"]): bool(e["success"]) for e in ref}
        both = set(mine) & set(theirs)
        gained += sum(mine[k] and not theirs[k] for k in both)
        lost += sum(theirs[k] and not mine[k] for k in both)
    out = f"{100 * diff:+.1f} points; paired episodes {gained} gained, {lost} lost, McNemar {fmt_p(mcnemar_exact(gained, lost))}"
    if len(per) > 1 and len(ref_per) > 1:
        seeds = [sum(bool(e["success"]) for e in run) / len(run) for run in per]
        ref_seeds = [sum(bool(e["success"]) for e in run) / len(run) for run in ref_per]
        return out + f"; seeds {fmt_p(seed_permutation_p(seeds, ref_seeds))}"
    return out


def curves(rows: list[tuple[str, Path]], png: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.4), dpi=100)
    for name, d in rows:
        log = [json.loads(line) for line in (d / "log.jsonl").read_text().splitlines() if line.strip()]
        log = [r for r in log if "loss" in r]
        ax.plot([r["step"] for r in log], [r["loss"] for r in log], label=name)
        marks = {r["step"]: r["loss"] for r in log}
        print(f"{name}: loss " + ", ".join(f"{marks[s]:.2f} (step {s})" for s in sorted(marks)
                                          if s in (100, 200, 300, 400, 600) or s == max(marks)))
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("training loss")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    write_figure(fig, png)
    print(f"wrote {png}")


def table(rows: list[tuple[str, list[Path]]], png: str | None) -> None:
    """The unperturbed table: one row per name, its seeds' evaluations pooled."""
    seeded = any(len(dirs) > 1 for _, dirs in rows)
    runs = {name: [episodes(d) for d in dirs] for name, dirs in rows}
    tasks = sorted({e["task"] for per in runs.values() for eps in per for e in eps})
    print("| encoder | " + " | ".join(tasks) + " | mean (Wilson 95%) |" + (" per seed |" if seeded else "")
          + " gripper never closed | against the first row |")
    print("|---" * (len(tasks) + 4 + seeded) + "|")
    first = next(iter(runs.values()))
    for i, (name, per) in enumerate(runs.items()):
        eps = [e for run in per for e in run]
        cells = [f"{sum(bool(e['success']) for e in eps if e['task'] == t)}/{sum(e['task'] == t for e in eps)}"
                 for t in tasks]
        seeds = " " + ", ".join(f"{100 * sum(bool(e['success']) for e in run) / len(run):.1f}%" for run in per)
        print(f"| {name} | " + " | ".join(cells) + f" | {rate(eps)} |" + (seeds + " |" if seeded else "")
              + f" {never_closed(eps)} | {versus(per, first) if i else '-'} |")
    if not png:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(6.0, 1.7 * len(rows)), 3.4), dpi=100)
    for i, (name, per) in enumerate(runs.items()):
        eps = [e for run in per for e in run]
        k, n = sum(bool(e["success"]) for e in eps), len(eps)
        lo, hi = wilson(k, n)
        m = 100 * k / n
        ax.bar(i, m, 0.6, yerr=[[m - lo], [hi - m]], capsize=4, color="C0" if i == 0 else "C1", alpha=0.6,
               label="pooled mean, Wilson 95%" if i == 0 else None)
        ax.scatter([i] * len(per), [100 * sum(bool(e["success"]) for e in run) / len(run) for run in per],
                   color="k", zorder=3, label="one training seed" if i == 0 else None)
    ax.set_xticks(range(len(runs)), [textwrap.fill(r, 24) for r in runs], fontsize=8)  # long row names wrap
    ax.set_ylim(0, 100)
    ax.set_ylabel("success rate (%)")
    ax.set_title(", ".join(tasks), fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    write_figure(fig, png)
    print(f"wrote {png}")


def against_first(rows: list[tuple[str, Path]]) -> None:
    """Each row against the first on the episodes both ran, unperturbed and under each factor:
    the episodes only the row solved, only the first solved, and the paired McNemar p; then the
    factors pooled. The same scenes under the same perturbation make the rows' outcomes pairs."""
    name0, d0 = rows[0]
    print(f"\n| encoder | factor | solved by it only, by {name0} only (McNemar) |")
    print("|---|---|---|")
    for name, d in rows[1:]:
        pooled = [0, 0]
        for f in ("",) + FACTORS:
            fd, fd0 = (d.parent / f"{d.name}-{f}", d0.parent / f"{d0.name}-{f}") if f else (d, d0)
            if not ((fd / "results.jsonl").is_file() and (fd0 / "results.jsonl").is_file()):
                continue
            mine = {(e["task"], e["seed"]): bool(e["success"]) for e in episodes(fd)}
            ref = {(e["task"], e["seed"]): bool(e["success"]) for e in episodes(fd0)}
            both = set(mine) & set(ref)
            only, only0 = sum(mine[k] and not ref[k] for k in both), sum(ref[k] and not mine[k] for k in both)
            if f:
                pooled[0] += only
                pooled[1] += only0
            print(f"| {name} | {f or 'none'} | {only}, {only0} ({fmt_p(mcnemar_p(only, only0))}) |")
        print(f"| {name} | the factors pooled | {pooled[0]}, {pooled[1]} ({fmt_p(mcnemar_p(*pooled))}) |")


def by_variation(eps: list[dict]) -> dict[tuple[str, int], tuple[int, int]]:
    """(task, variation) -> (successes, episodes)."""
    out: dict[tuple[str, int], tuple[int, int]] = {}
    for e in eps:
        key = (e["task"], int(e["variation"]))
        k, n = out.get(key, (0, 0))
        out[key] = (k + bool(e["success"]), n + 1)
    return out


def demo_variations(store: str) -> dict[tuple[str, int], int]:
    """(task, variation) -> successful episodes of a demos store."""

    from mvpdata.store.demos import open_demos

    out: dict[tuple[str, int], int] = {}
    for meta in open_demos(store).episodes:
        if meta.get("success"):
            key = (meta["task"], int(meta["variation"]))
            out[key] = out.get(key, 0) + 1
    return out


def variation_table(rows: list[tuple[str, list[Path]]], demos: dict | None = None) -> None:
    counts = [(name, by_variation([e for d in dirs for e in episodes(d)])) for name, dirs in rows]
    keys = sorted({k for _, c in counts for k in c})
    head = [f"{t} {v}" + (f" ({demos.get((t, v), 0)} demos)" if demos is not None else "") for t, v in keys]
    print("| row | " + " | ".join(head) + " |")
    print("|---|" + "---|" * len(keys))
    for name, c in counts:
        cells = [f"{c[k][0]}/{c[k][1]}" if k in c else "-" for k in keys]
        print(f"| {name} | " + " | ".join(cells) + " |")


def run(a) -> None:
    """The `mvpdata analyze evals` command: a holds its options (cli/analyze.py)."""
    names = []
    for r in a.rows:
        name, eq, spec = r.partition("=")
        if not eq or not name or not spec:
            raise ValueError(f"{r!r}: write each row as NAME=EVAL_DIR[,EVAL_DIR...]")
        if name in names:
            raise ValueError(f"{name}: names two rows; give each row a name of its own")
        names.append(name)
    for png in (a.png, a.curves):
        if png is not None and Path(png).suffix.lower() != ".png":
            raise ValueError(f"{png}: a picture's name ends in .png")
    if a.by_variation:
        variation_table([(r.split("=", 1)[0], folders(r.split("=", 1)[1])) for r in a.rows],
                        demo_variations(a.demos) if a.demos else None)
        return
    if a.curves:
        curves([(r.split("=", 1)[0], Path(r.split("=", 1)[1])) for r in a.rows], a.curves)
        return
    if not a.perturbed:
        table([(r.split("=", 1)[0], folders(r.split("=", 1)[1])) for r in a.rows], a.png)
        return
    rows = [(r.split("=", 1)[0], Path(r.split("=", 1)[1])) for r in a.rows]
    print("| encoder | factor | success (Wilson 95%) | same seeds unperturbed | change | lost, gained (McNemar) |")
    print("|---|---|---|---|---|---|")
    drawn = {}
    for name, d in rows:
        base = {(e["task"], e["seed"]): e for e in episodes(d)}
        drawn[name] = []
        for f in FACTORS:
            fd = d.parent / f"{d.name}-{f}"
            if not (fd / "results.jsonl").is_file():
                continue
            eps = episodes(fd)
            paired = [(e, base[(e["task"], e["seed"])]) for e in eps if (e["task"], e["seed"]) in base]
            ref = [r for _, r in paired]
            s, s0 = sum(bool(e["success"]) for e in eps), sum(bool(e["success"]) for e in ref)
            change = 100 * (s / len(eps) - s0 / max(1, len(ref)))
            lost = sum(bool(r["success"]) and not e["success"] for e, r in paired)
            gained = sum(bool(e["success"]) and not r["success"] for e, r in paired)
            print(f"| {name} | {f} | {rate(eps)} | {rate(ref)} | {change:+.1f} points "
                  f"| {lost}, {gained} ({fmt_p(mcnemar_p(lost, gained))}) |")
            drawn[name].append((f, 100 * s / len(eps), 100 * s0 / max(1, len(ref))))
    if len(rows) > 1:
        against_first(rows)
    if a.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import numpy as np

        fig, ax = plt.subplots(figsize=(7, 3.6), dpi=100)
        width = 0.8 / max(1, len(drawn))
        for i, (name, vals) in enumerate(drawn.items()):
            x = np.arange(len(vals)) + i * width
            ax.bar(x, [v[1] for v in vals], width, label=name)
            ax.scatter(x, [v[2] for v in vals], color="k", marker="_", s=200, zorder=3,
                       label="unperturbed, same seeds" if i == 0 else None)
        first = next(iter(drawn.values()), [])
        ax.set_xticks(np.arange(len(first)) + width * (len(drawn) - 1) / 2, [v[0] for v in first])
        ax.set_ylim(0, 100)
        ax.set_ylabel("success rate (%)")
        ax.legend(fontsize=8)
        ax.set_title("COLOSSEUM factors, open_drawer / turn_tap / meat_off_grill", fontsize=9)
        fig.tight_layout()
        write_figure(fig, a.png)
        print(f"wrote {a.png}")

