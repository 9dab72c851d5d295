"""A whole run's wall time, stage by stage, from study records (docs/benchmarks.md, "a whole run").

    python benchmarks/bench_run.py RECORD [RECORD ...]
    python benchmarks/bench_run.py results/table1/rvt-scratch/seed-0.json results/table1-long/rvt-scratch/seed-0.json

Each record (results/<study>/<row>/seed-<s>.json, written by `mvpdata study` / `mvpdata run
--record`) keeps the wall time of every stage it ran (from the stages' manifests), the machine
and the settings. This prints them side by side: a column a record, a row a stage, the policy's
steps and batch and the seconds a step, the total in minutes, and each record's machine, so a
run of today's code is set beside an earlier one's (the first record is the baseline of the
ratio). A stage a run found up to date (shared with an earlier run) has no time of its own in
that record and is shown as "-": compare runs that built the same stages.

Records are only comparable on the same kind of host at the same hour: these hosts differ 2-4x.
For a side-by-side figure run both codes in one session, one after the other.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _policy(rec: dict) -> tuple[int | None, int | None]:
    opts = (rec.get("settings", {}).get("policy") or {}).get("options", {})
    return opts.get("steps"), opts.get("batch_size")


def _machine(m: dict) -> str:
    """A record's machine: model, cores and vector units (records before machine.isa say so)."""
    units = " ".join(m["isa"]) if "isa" in m else "units not recorded"
    return f"{m.get('cpu')}, {m.get('cores')} cores" + (f", {units}" if units else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("records", nargs="+", type=Path)
    a = ap.parse_args()
    recs = []
    for path in a.records:
        try:
            recs.append(json.loads(path.read_text()))
        except (OSError, ValueError) as exc:
            raise SystemExit(f"{path}: cannot be read as a record ({exc})") from None
    names = [f"{r.get('row')} seed {r.get('seed')} ({r.get('study')})" for r in recs]
    stages: list[str] = []
    for r in recs:
        stages += [s for s in r.get("stage_seconds", {}) if s not in stages]
    print("| stage | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(recs))
    for s in stages:
        cells = [f"{r['stage_seconds'][s]:.0f} s" if isinstance(r.get("stage_seconds", {}).get(s), (int, float)) else "-"
                 for r in recs]  # None: a manifest without a finish time
        print(f"| {s} | " + " | ".join(cells) + " |")
    steps = [_policy(r) for r in recs]
    print("| policy steps x batch | " + " | ".join(f"{n} x {b}" for n, b in steps) + " |")
    per = []
    for r, (n, _) in zip(recs, steps):
        t = r.get("stage_seconds", {}).get("policy")
        per.append(f"{t / n:.2f} s" if t and n else "-")
    print("| a policy step | " + " | ".join(per) + " |")
    totals = [sum(v for v in r.get("stage_seconds", {}).values() if isinstance(v, (int, float))) for r in recs]
    ratio = [f"{t / 60:.1f} min" + (f" ({t / totals[0]:.2f}x)" if i and totals[0] else "") for i, t in enumerate(totals)]
    print("| total | " + " | ".join(ratio) + " |")
    print("| machine | " + " | ".join(_machine(r.get("machine", {})) for r in recs) + " |")


if __name__ == "__main__":
    main()
