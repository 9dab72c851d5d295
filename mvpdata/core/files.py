"""Files written where someone else may have planted a link: every file mvpdata makes beside or
inside an output is written under a fresh temporary name (created with O_EXCL, so never through a
link that was waiting there) and renamed into place (a rename replaces a link, it does not follow
it); lock files are opened with O_NOFOLLOW and are refused when they are not a plain file that
mvpdata made.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import stat
import tempfile
from pathlib import Path

#: what mvpdata writes into its lock files (core.locks.lock_output)
LOCK_TEXT = re.compile(r"pid \d+ on \S* since \d{4}-\d\d-\d\d \d\d:\d\d:\d\d")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write data to path through a new temporary file in the same folder, then rename: a kill
    leaves the old file or the new one, and a link planted at path or at any temporary name is
    replaced, never written through."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes the file 0600; the file it becomes gets the mode a plain open would give
        # (0666 less the umask), so a data set's manifest stays readable to the group it is shared with
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_npz(path: str | Path, arrays: dict) -> None:
    """numpy arrays as one compressed .npz (np.load reads it), written atomically and the same bytes
    for the same arrays: every member dated 1980-01-01 (numpy's savez dates them now)."""
    import io
    import zipfile

    import numpy as np

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with z.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asarray(arrays[name]), allow_pickle=False)
    atomic_write(path, buf.getvalue())


@contextlib.contextmanager
def replaced(path: str | Path):
    """For writers that need a file name (torch.save, a video muxer): yields a name in a fresh
    private folder beside path (made with mkdir's O_EXCL semantics, so nothing can wait in it),
    whose last component is `<name>.tmp` as a fixed temporary name would be (torch.save records
    the file's stem inside its archive: the bytes do not depend on the folder); on success the
    file is renamed onto path. The folder is removed either way."""
    path = Path(path)
    folder = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
    tmp = folder / f"{path.name}.tmp"
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


class LinkRefused(OSError):
    """A file mvpdata writes is a symbolic link, a hard link or not a plain file."""


def read_plain(path: str | Path, *, below: str | Path | None = None, links: bool = False) -> bytes:
    """The bytes of a file read as carefully as mvpdata writes: refused (LinkRefused, one line
    naming the path) where the file, or any folder between `below` and it, is a symbolic link,
    or where it is not a regular file (a FIFO, a device, a folder). Opened with O_NOFOLLOW and
    O_NONBLOCK, so that nothing planted there can block the read. links=True follows a link at
    the file itself (an input the user's own folder links in, a mesh's shared texture) and still
    refuses anything but a regular file at its end."""
    path = Path(path)
    if below is not None:
        base = Path(below)
        try:
            parts = path.relative_to(base).parts
        except ValueError:
            raise LinkRefused(f"{path}: does not lie inside {base}") from None
        for folder in [base] + [base.joinpath(*parts[:i]) for i in range(1, len(parts))]:
            if folder.is_symlink():
                raise LinkRefused(f"{folder}: is a symbolic link; {path} is read only through plain folders")
    try:
        nofollow = 0 if links else os.O_NOFOLLOW
        fd = os.open(path, os.O_RDONLY | nofollow | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise LinkRefused(f"{path}: is a symbolic link; it is read only as a plain file") from None
        raise
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise LinkRefused(f"{path}: is not a regular file (a FIFO, device or folder); it is not read")
        chunks = []
        while True:
            block = os.read(fd, 1 << 20)
            if not block:
                return b"".join(chunks)
            chunks.append(block)
    finally:
        os.close(fd)


def open_lock_file(path: Path) -> tuple[int, bool]:
    """(fd, created) for a lock file opened read-write without following a link. Refuses
    (LinkRefused) a symbolic link, a file with other hard links, anything but a plain file, and a
    file that holds text other than an mvpdata lock's, naming it: such a file may be someone's
    data, and a lock is truncated and rewritten."""
    flags = os.O_RDWR | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    created = True
    try:
        fd = os.open(path, flags | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        created = False
        try:
            fd = os.open(path, flags)
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise LinkRefused(f"{path}: is a symbolic link where mvpdata keeps a writer lock (mvpdata never "
                                  "makes one; it could point at a file the lock would overwrite): remove it") from None
            raise
    st = os.fstat(fd)
    reason = None
    if not stat.S_ISREG(st.st_mode):
        reason = "is not a plain file"
    elif st.st_nlink != 1:
        reason = f"has {st.st_nlink} hard links (a lock mvpdata made has one)"
    else:
        text = os.pread(fd, 400, 0).decode(errors="replace").strip()
        if text and not LOCK_TEXT.fullmatch(text):
            reason = "holds other text than an mvpdata lock's"
    if reason:
        os.close(fd)
        raise LinkRefused(f"{path}: {reason}, where mvpdata keeps a writer lock; it is left as it is: "
                          "remove it if it is not yours")
    return fd, created


def mount_options(path: Path) -> tuple[str, str] | None:
    """(file system type, its mount and super options) of the mount that holds path, from
    /proc/self/mountinfo (Linux), or None."""
    try:
        lines = Path("/proc/self/mountinfo").read_text().splitlines()
    except OSError:
        return None
    target = str(Path(path).resolve())
    best = None
    for line in lines:
        left, _, right = line.partition(" - ")
        f = left.split()
        r = right.split()
        if len(f) < 6 or len(r) < 3:
            continue
        mnt = f[4].replace("\\040", " ")
        if (target == mnt or target.startswith(mnt.rstrip("/") + "/")) and (best is None or len(mnt) > len(best[0])):
            best = (mnt, r[0], f[5] + "," + r[2])
    return None if best is None else (best[1], best[2])


def write_figure(fig, path: str | Path, **savefig) -> Path:
    """Save a matplotlib figure as a PNG at exactly path through atomic_write (matplotlib's own
    savefig opens the name and writes through a link planted there). A name that does not end in
    .png is refused: savefig would add the suffix and write another file than the one named."""
    import io

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"{path}: a picture's name ends in .png")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", **savefig)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, buf.getvalue())
    return path


def write_image(img, path: str | Path, **save) -> Path:
    """Save a PIL image at path through atomic_write, in the format its suffix names (.png, .gif)."""
    import io

    from PIL import Image

    path = Path(path)
    fmt = Image.registered_extensions().get(path.suffix.lower())
    if fmt is None:
        raise ValueError(f"{path}: a picture's name ends in .png, .gif, .jpg or another image suffix")
    buf = io.BytesIO()
    img.save(buf, format=fmt, **save)
    atomic_write(path, buf.getvalue())
    return path


def open_append(path: str | Path):
    """A text file opened to append lines (a resume ledger, a loss log) without following a link:
    one planted at its name is refused (OSError), not written through."""
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0),
                 0o666)
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise LinkRefused(f"{path}: is not a plain file; mvpdata appends only to files it made")
    return os.fdopen(fd, "a")
