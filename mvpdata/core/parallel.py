"""How a stage maps a function over work units: worker processes, a resume ledger, progress.

A work unit is whatever one worker writes as whole shards (a group of objects, say). When a unit is
done its result is written, atomically, to ``<ledger>/<unit>.json``; a rerun skips units that have
a ledger entry, so a build killed at any moment resumes where it stopped. Units are independent
and their outputs depend only on their inputs, so the bytes do not depend on the worker count.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from tqdm import tqdm

from mvpdata.core.outputs import mark_kept


class TooManyFailures(RuntimeError):
    """Raised when a stage passes its --max-failures; finished units stay in the ledger."""


def slice_key(key: str) -> int:
    """The stable 64-bit hash that --shard slices by: the first 8 bytes of sha256(key), little-endian."""
    import hashlib

    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")


def slice_of(key: str, shard: tuple[int, int]) -> bool:
    """Whether key falls in slice I of N (shard = (I, N)): slice_key(key) mod N."""
    i, n = shard
    if n == 1:
        return True
    return slice_key(key) % n == i


def parse_shard(text: str | None) -> tuple[int, int]:
    """'I/N' -> (I, N) with 0 <= I < N."""
    if not text:
        return (0, 1)
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise ValueError(f"--shard must look like I/N (e.g. 0/4), not {text!r}") from None
    if not (n >= 1 and 0 <= i < n):
        raise ValueError(f"--shard {text}: need 0 <= I < N")
    return (i, n)


def read_ledger(ledger: Path) -> dict[int, dict]:
    done = {}
    if ledger.is_dir():
        for f in ledger.glob("*.json"):
            try:
                done[int(f.stem)] = json.loads(f.read_text())
            except (ValueError, OSError):
                continue  # a torn write from a kill: redo that unit
    return done


def _write_entry(ledger: Path, unit: int, result: dict) -> None:
    from mvpdata.core.files import atomic_write

    atomic_write(ledger / f"{unit:08d}.json", json.dumps(result))


def process_context(start: str):
    """fork starts workers in milliseconds, but is only safe before torch or numba have started
    thread pools in this process; stages that render use "spawn"."""
    if start == "fork" and not sys.platform.startswith("linux"):
        start = "spawn"
    return mp.get_context(start)


def worker_init() -> None:
    """In a stage's worker process: the workers share the cores, so one compute thread each
    (mvpdata.ops.render reads MVPDATA_THREADS; torch and OpenMP read OMP_NUM_THREADS when imported,
    and a torch already imported is told directly)."""
    os.environ["MVPDATA_THREADS"] = "1"
    os.environ["OMP_NUM_THREADS"] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def run_units(
    fn: Callable[[tuple], dict],
    units: list[tuple],
    *,
    ledger: Path,
    workers: int = 1,
    desc: str = "units",
    unit_size: Callable[[tuple], int] = lambda u: 1,
    max_failures: int | None = None,
    on_result: Callable[[dict], None] | None = None,
    progress: bool = True,
    start: str = "fork",
) -> dict[int, dict]:
    """Run fn over units (each a tuple whose first element is its integer id), resuming from ledger.

    fn returns a JSON-serialisable dict, with "n_failed" counting failed items in it. Returns
    {unit id: result} for all units. on_result sees each new result in the main process."""
    ledger.mkdir(parents=True, exist_ok=True)
    done = read_ledger(ledger)
    todo = [u for u in units if u[0] not in done]
    total = sum(unit_size(u) for u in units)
    failures = sum(r.get("n_failed", 0) for r in done.values())
    bar = tqdm(total=total, initial=total - sum(unit_size(u) for u in todo), desc=desc, unit="obj",
               disable=not progress, file=sys.stderr, dynamic_ncols=True)

    def results() -> Iterable[dict]:
        if workers <= 1 or len(todo) <= 1:
            for u in todo:
                yield fn(u)
            return
        # a worker that dies (a segfault in a library, the OOM killer) raises BrokenProcessPool
        # here instead of hanging; what finished is in the ledger
        with ProcessPoolExecutor(min(workers, len(todo)), mp_context=process_context(start), initializer=worker_init) as pool:
            futures = [pool.submit(fn, u) for u in todo]
            try:
                for fut in as_completed(futures):
                    yield fut.result()
            finally:
                for fut in futures:
                    fut.cancel()

    try:
        for res in results():
            _write_entry(ledger, res["unit"], res)
            mark_kept(ledger.parent)  # the ledger lives in the output folder
            done[res["unit"]] = res
            failures += res.get("n_failed", 0)
            bar.update(res.get("n_items", 1))
            if on_result:
                on_result(res)
            if max_failures is not None and failures > max_failures:
                raise TooManyFailures(f"{failures} failures exceed --max-failures {max_failures}; "
                                      "finished work is kept, rerun to resume")
    finally:
        bar.close()
    return done
