"""One writer per output: an flock(2) on a lock file beside the output (.<name>.lock), held by
the writing process. The kernel drops it when the process dies, kill -9 included, so a killed
build resumes; a second writer is refused with who holds it."""

from __future__ import annotations

import fcntl
import os
import socket
import sys
import time
from pathlib import Path

from mvpdata.core.errors import StageError

# one writer per output: an flock on a file beside the output, held by the writing process (the
# kernel drops it when the process dies, kill -9 included, so a killed build resumes)
_LOCKS: dict[str, int] = {}


def _lock_path(out: Path) -> Path:
    o = Path(out).resolve()
    return o.parent / f".{o.name}.lock"


def lock_output(out: Path, *, note: bool = True) -> bool:
    """Take the output's writer lock, or raise StageError naming who holds it. Re-entrant within
    a process (a stage resumed in the same process keeps it). Returns whether the lock file was
    made here (a refused command removes it again: it leaves nothing behind). note: write this
    process into the lock file (False for a look that writes nothing: the take-up's).

    The lock file is opened without following links and only ever rewritten when it is a plain
    file holding an mvpdata lock's text (mvpdata.core.files.open_lock_file). A file system whose locks
    cannot be taken (Lustre mounted without `flock`) is an error, not a silent pass; one whose
    locks are node-local (Lustre's `localflock`) is warned about (docs/cluster.md)."""
    from mvpdata.core.files import LinkRefused, mount_options, open_lock_file

    key = str(Path(out).resolve())
    if key in _LOCKS:
        return False
    path = _lock_path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, created = open_lock_file(path)
    except LinkRefused as exc:
        raise StageError(str(exc)) from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another process"
        os.close(fd)
        raise StageError(f"{out}: another mvpdata process is writing it ({holder}); wait for it to finish, "
                         "or choose another --out") from None
    except OSError as exc:
        os.close(fd)
        if created:
            path.unlink(missing_ok=True)
        raise StageError(f"{out}: its writer lock {path} cannot be taken on this file system ({exc.strerror or exc}); "
                         "mvpdata refuses to write without one. On Lustre, mount with -o flock (docs/cluster.md); "
                         "else write to a file system with working flock(2) locks") from None
    mount = mount_options(path.parent)
    if mount and mount[0] == "lustre" and "localflock" in mount[1].split(","):
        print(f"mvpdata: warning: {path.parent} is on Lustre mounted with localflock: the writer lock of {out} "
              "keeps out writers on this node only; never run two jobs on one output (docs/cluster.md)",
              file=sys.stderr)
    if not note:
        _LOCKS[key] = fd
        return created
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%Y-%m-%d %H:%M:%S')}".encode(), 0)
    _LOCKS[key] = fd
    return created


def unlock_output(out: Path, *, remove: bool = False) -> None:
    """Release the output's writer lock (remove: and delete the lock file, while still holding it)."""
    fd = _LOCKS.pop(str(Path(out).resolve()), None)
    if fd is not None:
        if remove:
            _lock_path(out).unlink(missing_ok=True)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
