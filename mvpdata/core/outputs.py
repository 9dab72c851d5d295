"""An output's life, for every stage, training and evaluation: the checks on where it may be
(never an input, a folder around one, the current directory), the writer lock beside it (core.locks), the
decision to resume, rebuild or find it up to date (prepare_output), the inputs' check against
their manifests (check_input, with verified stamps so an unchanged store is not rehashed), and
the finish (finish_output). The work itself is mapped over units by mvpdata.core.parallel.
"""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from mvpdata.core.errors import StageError
from mvpdata.core.files import atomic_write
from mvpdata.core.locks import lock_output, unlock_output

BUILD_FILE = "_build.json"
#: an unfinished output's clock: {"kept_s": the wall seconds its stage's processes have spent on it
#: up to the last work they kept}; a run that resumes after a kill reads it (mark_kept, finish_output)
CLOCK_FILE = "_clock.json"


_REPLACE_CHANGED = contextvars.ContextVar("replace_changed", default=False)
_ONLY_IF_FINISHED = contextvars.ContextVar("only_if_finished", default=False)


class NotFinishedHere(Exception):
    """Raised by prepare_output inside only_if_finished() when out is not a finished, intact output
    of this exact build. Not a StageError: it passes a command's error path (cli.common) unprinted,
    to the caller that asked."""


@contextlib.contextmanager
def replace_changed():
    """Within this block, a stage whose output was made with other settings or inputs replaces it
    instead of refusing (what a pipeline run asks for: outputs follow their inputs)."""
    token = _REPLACE_CHANGED.set(True)
    try:
        yield
    finally:
        _REPLACE_CHANGED.reset(token)


@contextlib.contextmanager
def only_if_finished():
    """Within this block, prepare_output only looks: it returns out's manifest when out already
    holds a finished, intact output of this exact build (the same identity: settings and input
    hashes), and otherwise raises NotFinishedHere, having created, resumed or removed nothing. What
    a pipeline run uses to take up an equal output made under another name (run_pipeline)."""
    token = _ONLY_IF_FINISHED.set(True)
    try:
        yield
    finally:
        _ONLY_IF_FINISHED.reset(token)


def is_mvpdata_output(out: Path) -> bool:
    """Whether a folder is one mvpdata wrote: it holds a stage's build file, or a manifest with the
    header every stage writes (stage and mvpdata_version)."""
    from mvpdata import contract

    if (out / BUILD_FILE).is_file():
        return True
    m = out / contract.MANIFEST_NAME
    if not m.is_file():
        return False
    try:
        man = json.loads(m.read_text())
    except (ValueError, OSError):
        return False
    return isinstance(man, dict) and "stage" in man and "mvpdata_version" in man


def check_output_path(out: Path, inputs: Sequence[Path | str] = ()) -> None:
    """Refuse an output that is, contains or lies inside one of the command's inputs, or that is
    the current directory, an ancestor of it, the home folder or a file system root."""
    from mvpdata.core import location as loc

    try:
        loc.refuse_url_output(out)
    except ValueError as exc:
        raise StageError(str(exc)) from None
    o = Path(out).resolve()
    cwd = Path.cwd().resolve()
    if o == cwd or o in cwd.parents:
        raise StageError(f"{out}: is the current directory or one of its parents; give an output folder of its own")
    if o == Path.home().resolve() or o == Path(o.anchor):
        raise StageError(f"{out}: is the home folder or a file system root; give an output folder of its own")
    for p in inputs:
        if p is None:
            continue
        if loc.is_url(p):
            lp = loc.local_path(p)  # a file:// input is the folder it names
            if lp is None:
                continue  # an object store or web server: an output on a file system cannot lie inside it
        elif isinstance(p, str) and ":" in p and not Path(p).exists():
            continue  # a source name, not a path (builtin:pybullet)
        else:
            lp = Path(p)
        ip = lp.resolve()
        if ip == o:
            raise StageError(f"{out}: is the command's own input; choose another --out")
        if ip in o.parents:
            raise StageError(f"{out}: lies inside the command's input {p}; choose an --out outside it")
        if o in ip.parents:
            raise StageError(f"{out}: contains the command's input {p}; choose another --out")


def remove_output(out: Path, inputs: Sequence[Path | str] = ()) -> None:
    """Delete an output folder for --overwrite, only if mvpdata wrote it and it is no input."""
    check_output_path(out, inputs)
    if out.is_symlink() or not out.is_dir():
        raise StageError(f"{out}: is not a folder mvpdata wrote (a file or a link); remove it yourself")
    if not is_mvpdata_output(out):
        raise StageError(f"{out}: holds no manifest.json or {BUILD_FILE} of an mvpdata stage, so --overwrite will not "
                         "delete it (it may hold files of yours); remove it yourself or choose another --out")
    forget_verified(out)
    shutil.rmtree(out)


# stores verified against their manifests in this process: (path) -> manifest file's (mtime, size)
_VERIFIED: dict[str, tuple] = {}


def _manifest_stamp(path):
    from mvpdata import contract
    from mvpdata.core import location as loc

    if loc.is_url(path):  # no reliable mtime on every object store: the manifest's own bytes
        return hashlib.sha256(loc.read_bytes(loc.join(path, contract.MANIFEST_NAME))).hexdigest()
    m = Path(path) / contract.MANIFEST_NAME
    st = m.stat()
    return (st.st_mtime_ns, st.st_size)


def record_verified(out: Path, blocks: dict[str, list[str]] | None = None) -> None:
    """Note, beside a local store whose every byte was just checked against its manifest, the size
    and mtime of each of its files (and blocks: each array's block digests), so that a later
    process can trust it, or the blocks whose files are unchanged, without rehashing them
    (mvpdata.core.stamps). Best effort: a store on a read-only disk is checked in full each time."""
    from mvpdata.core import location as loc
    from mvpdata.core import stamps

    if not loc.is_url(out):
        stamps.write_stamp(Path(out), blocks)


def unchanged_since_verified(out: Path) -> bool:
    """Whether every file of a local store has the size and mtime it had when record_verified()
    last vouched for it (none added, none removed, none racily clean). False for a URL, or when
    nothing was recorded."""
    from mvpdata.core import location as loc
    from mvpdata.core import stamps

    if loc.is_url(out):
        return False
    return stamps.all_unchanged(Path(out), stamps.read_stamp(Path(out)))


def forget_verified(out: Path) -> None:
    from mvpdata.core import location as loc
    from mvpdata.core import stamps

    if not loc.is_url(out):
        stamps.stamp_path(out).unlink(missing_ok=True)


def check_input(path: Path | str, what: str = "input") -> None:
    """Refuse to read a damaged or unfinished store: its manifest must exist and every output hash
    must match it (mvpdata.core.verify.verify: a deleted chunk reads as zeros, a flipped byte as other
    data, and both change the content hash). Verified once per process unless its manifest changes,
    and not rehashed at all while its files keep the sizes and mtimes they had when a full check by
    its own stage (finding it up to date) last vouched for them (record_verified); `mvpdata
    manifest verify` always rehashes."""
    from mvpdata.core import location as loc
    from mvpdata.core.verify import verify

    path = loc.location(path)
    key = loc.identity(path)
    try:
        stamp = _manifest_stamp(path)
    except ValueError as exc:  # a URL whose scheme is unknown or whose package is missing
        raise StageError(str(exc)) from None
    except OSError:
        raise StageError(f"{path}: no manifest.json: not a finished mvpdata store (did the stage that makes it "
                         "finish?)") from None
    if _VERIFIED.get(key) == stamp:
        return
    if unchanged_since_verified(path):
        _VERIFIED[key] = stamp
        return
    try:
        problems = verify(path)
    except (OSError, ValueError) as exc:
        raise StageError(f"{path}: cannot be checked ({exc})") from None
    if problems:
        shown = "; ".join(problems[:4]) + (f"; and {len(problems) - 4} more" if len(problems) > 4 else "")
        raise StageError(f"{path}: the {what} is damaged ({shown}); rerun the command that made it: it finds the "
                         "damage and rebuilds")
    _VERIFIED[key] = stamp


def prepare_output(out: Path, identity: dict, *, overwrite: bool, create: Callable[[], None],
                   inputs: Sequence[Path | str] = (), stage: str) -> dict | None:
    """Decide what a stage does with its output folder, holding its writer lock from here on.

    Returns the finished manifest when out already holds this exact build (nothing to do; the lock
    is released); otherwise resumes an unfinished build with the same identity, or (for a new
    out, or with overwrite) calls create() to make a fresh store. Refuses an out built with other
    settings, unless inside replace_changed(); refuses an out that is one of `inputs` or the
    current directory; deletes only folders mvpdata wrote (remove_output). An output belongs to
    the stage that made it: an out holding another stage's output (its manifest's `stage` other
    than `stage`) is refused, with or without overwrite."""
    check_output_path(out, inputs)
    if _ONLY_IF_FINISHED.get():
        return _finished(out, identity)
    refuse_linked_folder(out)
    refuse_other_stage(out, stage)
    created = lock_output(out)
    try:
        done = _prepare(out, identity, overwrite, create, inputs)
        if done is None:
            _start_clock(out)
        return done
    except BaseException:
        if not out.exists():
            unlock_output(out, remove=created)
        elif created and not (out / BUILD_FILE).exists():
            unlock_output(out, remove=True)  # refused before writing anything
        raise


def held_stage(out: Path) -> str | None:
    """The stage whose output `out` holds (its manifest's `stage`, read from the head), or None."""
    from mvpdata import contract
    from mvpdata.core.manifest import manifest_head

    if not out.is_dir() or out.is_symlink():
        return None
    value = manifest_head(out / contract.MANIFEST_NAME, "stage")
    return value if isinstance(value, str) else None


def refuse_linked_folder(out: Path) -> None:
    """StageError for an output folder that is a symbolic link (to a folder or to nothing), or
    that lies under a link to nothing: its lock file, its folders and its files would be made
    wherever the link points. (A plain file an output writes, a PNG say, replaces a link at its
    name instead: core.files.atomic_write.)"""
    if Path(out).is_symlink():
        raise StageError(f"{out}: is a symbolic link{'' if Path(out).exists() else ' to nothing'}; an output is written "
                         "only into a folder of its own, never through a link (remove it, or give the folder it names)")
    for up in Path(out).absolute().parents:  # folders would be made at a dangling link's target
        if up.is_symlink() and not up.exists():
            raise StageError(f"{out}: {up} on its way is a symbolic link to nothing; no folder is made through it")


def refuse_other_stage(out: Path, stage: str | None) -> None:
    """StageError if out holds the output of a stage other than `stage`: no command replaces an
    output another command made (a site written over an eval folder, a views store)."""
    held = held_stage(out) if stage else None
    if held is not None and held != stage:
        raise StageError(f"{out}: holds the output of {held}, and an output belongs to the stage that made it "
                         f"(not replaced, with or without --overwrite); choose another --out for {stage}")


def output_damage(out: Path) -> list[str]:
    """What differs between a finished local output and its manifest (verify), or [] when a
    recorded verification still vouches for its files; an intact output is stamped verified for
    later (record_verified: a file beside it, never in it), so a rerun does not rehash it."""
    from mvpdata.core.verify import verify

    damage = verify(out, record=True)  # rehashes only the blocks whose files changed since a stamp
    if not damage:
        _VERIFIED[str(out.resolve())] = _manifest_stamp(out)
    return damage


def _finished(out: Path, identity: dict) -> dict:
    """out's manifest if out is a finished, intact output of this identity; else NotFinishedHere.
    The writer lock is held while it looks, so an output another process is writing is not taken."""
    from mvpdata import contract
    from mvpdata.core.manifest import inputs_changed, read_manifest

    if not out.is_dir() or out.is_symlink():
        raise NotFinishedHere(f"{out}: not an output folder")
    try:
        created = lock_output(out, note=False)  # held while it looks; the lock file is not rewritten
    except StageError as exc:  # another process is writing it
        raise NotFinishedHere(str(exc)) from None
    try:
        m = out / contract.MANIFEST_NAME
        if (out / BUILD_FILE).exists() or m.is_symlink() or not m.is_file():
            raise NotFinishedHere(f"{out}: not finished")
        man = json.loads(m.read_text())
        if man.get("identity") != identity:
            raise NotFinishedHere(f"{out}: made with other settings or inputs")
        changed = inputs_changed(man, store=out)
        if changed:
            raise NotFinishedHere(f"{out}: an input changed since it was built ({changed[0]})")
        damage = output_damage(out)
        if damage:
            raise NotFinishedHere(f"{out}: damaged ({'; '.join(damage[:3])})")
        odd = inconsistent(out, man)
        if odd:
            raise NotFinishedHere(f"{out}: its manifest does not describe what it holds ({odd[0]})")
        return read_manifest(out)  # with its records, as the stage that made it returned it
    except (OSError, ValueError) as exc:
        raise NotFinishedHere(f"{out}: cannot be read ({exc})") from None
    finally:
        unlock_output(out, remove=created)


def inconsistent(out: Path, man: dict) -> list[str]:
    """What a take-up can cheaply check beyond the manifest's own hashes, since a manifest is not
    signed (its identity and stage_sha256 could have been copied from another output's): the
    stored uids against the identity's items hash, and the stored shapes against its settings
    (points per object, image size, views). [] when all agree (or nothing applies)."""
    import hashlib

    import zarr

    ident, outs = man.get("identity") or {}, man.get("outputs") or {}
    odd = []
    if isinstance(ident.get("items_sha256"), str) and "uids" in outs:
        try:
            uids = [str(u) for u in zarr.open_group(str(out), mode="r")["uids"][:]]
        except Exception as exc:  # zarr raises many types for a store that is not what it says
            return [f"its uids cannot be read ({type(exc).__name__})"]
        if hashlib.sha256("\n".join(uids).encode()).hexdigest() != ident["items_sha256"]:
            odd.append("the stored uids are not the objects its identity names")
    n, b = ident.get("points"), ident.get("objects_per_shard")
    if isinstance(n, int) and isinstance(b, int) and n > 0 and b > 0 and "xyz" in outs and "offsets" in outs:
        m = outs["offsets"]["shape"][0]
        if outs["xyz"]["shape"][0] != -(-m // b) * b * n:
            odd.append(f"xyz holds {outs['xyz']['shape'][0]} rows, not {m} objects of {n} points")
    size, views = ident.get("image_size"), ident.get("views")
    if isinstance(size, int) and isinstance(views, list) and "rgb" in outs and len(outs["rgb"]["shape"]) == 5:
        shape = outs["rgb"]["shape"]  # a views store's: (samples, views, 3, size, size)
        if shape[-2:] != [size, size] or shape[1] != len(views):
            odd.append(f"rgb is {shape}, not {len(views)} views of {size} px")
    return odd


def _prepare(out: Path, identity: dict, overwrite: bool, create: Callable[[], None], inputs) -> dict | None:
    from mvpdata import contract
    from mvpdata.core.manifest import inputs_changed, params_match, read_manifest

    build_file = out / BUILD_FILE
    if out.exists() and not out.is_dir():
        raise StageError(f"{out}: is a file, not an output folder; choose another --out")
    finished = None  # a finished output's manifest, if out holds one
    if out.exists() and not build_file.is_file() and (out / contract.MANIFEST_NAME).is_file():
        finished = json.loads((out / contract.MANIFEST_NAME).read_text())
        finished = finished if isinstance(finished, dict) else None
    # a finished build of these settings whose input files were rewritten since: made from other inputs
    changed = inputs_changed(finished, store=out) if finished is not None and finished.get("identity") == identity else []
    if out.exists() and not overwrite and _REPLACE_CHANGED.get():
        prev = json.loads(build_file.read_text()) if build_file.is_file() else None
        if prev is None and finished is not None:
            prev = finished.get("identity")
        if (prev is not None and prev != identity) or changed:
            overwrite = True  # made with other settings or inputs: rebuilt
    if out.exists() and not overwrite:
        prev = json.loads(build_file.read_text()) if build_file.is_file() else None
        if prev is None and finished is not None:
            man = finished
            if changed:
                raise StageError(f"{out}: an input changed since it was built ({'; '.join(changed)}); "
                                 "pass --overwrite to rebuild it, or choose another --out")
            if man.get("identity") == identity:
                damage = output_damage(out)
                if not damage:
                    unlock_output(out, remove=True)
                    return read_manifest(out)  # up to date: with its records, as a fresh build returns it
                # damaged since it was built: rebuilt from scratch (its inputs decide its bytes)
                print(f"{out}: damaged ({'; '.join(damage[:3])}); rebuilding it", file=sys.stderr)
                remove_output(out, inputs)
                create()
                atomic_write(build_file, json.dumps(identity, indent=1))
                return None
            prev = man.get("identity")
        if prev is None:
            if not any(out.iterdir()):  # an empty folder (made by hand, or by a killed run): ours to fill
                out.rmdir()
                create()
                atomic_write(build_file, json.dumps(identity, indent=1))
                return None
            what = "an mvpdata output of another stage" if is_mvpdata_output(out) else "not an mvpdata output"
            raise StageError(f"{out}: exists and is {what} (no unfinished run of this stage); choose another --out"
                             + (", or pass --overwrite to replace it" if is_mvpdata_output(out) else ""))
        diff = params_match(prev, identity)
        if diff:
            raise StageError(f"{out}: an earlier run used other settings ({', '.join(diff)}); "
                             "pass --overwrite to start again, or choose another --out")
        return None
    if out.exists():
        remove_output(out, inputs)
    create()
    atomic_write(build_file, json.dumps(identity, indent=1))
    return None


#: resolved output path -> (time.monotonic() when this process took it up, the seconds its
#: earlier processes had spent on it up to their last kept work)
_CLOCKS: dict[str, tuple[float, float]] = {}


def _start_clock(out: Path) -> None:
    """This process starts (or resumes) the work on out: note when, and what the clock file says
    the killed processes before it spent (0 for a fresh output, which has no clock file)."""
    import stat

    from mvpdata.core.manifest import seconds_value

    prior = 0.0
    try:
        # a link, a fifo or a device planted in its place is not read (nor waited on): nothing counted
        fd = os.open(out / CLOCK_FILE, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
        try:
            raw = os.read(fd, 4096) if stat.S_ISREG(os.fstat(fd).st_mode) else b""
        finally:
            os.close(fd)
        prior = seconds_value(json.loads(raw)["kept_s"])
    except (OSError, ValueError, KeyError, TypeError):
        pass  # no clock (a fresh output), one cut short or not ours: nothing earlier is counted
    _CLOCKS[str(Path(out).resolve())] = (time.monotonic(), prior)


def mark_kept(out: Path) -> None:
    """The stage working on out has just kept work that a resume will not redo (a ledger entry, a
    checkpoint, an evaluated episode's line): the clock file now holds the wall seconds spent on
    out so far, so a run resumed after a kill can count its killed processes' time (the
    manifest's earlier_seconds). Work a kill loses after this point is not counted: it is redone.
    Nothing is written for an out this process did not prepare (prepare_output)."""
    clock = _CLOCKS.get(str(Path(out).resolve()))
    if clock is not None:
        start, prior = clock
        atomic_write(Path(out) / CLOCK_FILE, json.dumps({"kept_s": round(prior + time.monotonic() - start, 3)}))


def finish_output(out: Path, manifest: dict, *, blocks: dict[str, list[str]] | None = None) -> dict:
    """Write the manifest, then drop the resume ledger, the clock and the build file.

    blocks: each output array's block digests (hex) as the writer hashed them while writing: the
    output is stamped with them (mvpdata.core.stamps), so the first check of it (a merge of its
    shards, the next stage's take-up) rehashes only the blocks whose files changed since, or
    were written within 2 s of the stamp, instead of every block.

    The manifest's earlier_seconds: the wall seconds that killed runs before this one spent on the
    output, up to their last kept work (0 when one process did it all); with created/finished
    (this process's span), the stage's whole time."""
    from mvpdata import contract
    from mvpdata.core.manifest import metadata_hashes, write_manifest

    meta = metadata_hashes(out)
    if meta:  # a zarr store: its own metadata is part of what verify checks
        manifest["metadata"] = meta
    clock = _CLOCKS.pop(str(Path(out).resolve()), None)
    manifest["earlier_seconds"] = round(clock[1], 3) if clock else 0.0
    write_manifest(out, manifest)
    shutil.rmtree(out / contract.LEDGER_DIR, ignore_errors=True)
    (out / CLOCK_FILE).unlink(missing_ok=True)
    (out / BUILD_FILE).unlink(missing_ok=True)
    if blocks is not None:
        record_verified(out, blocks)
    unlock_output(out, remove=True)
    return manifest
