"""Where a store lies: a local folder (a `Path`) or a URL that fsspec opens (`file://`,
`s3://`, `gs://`, `memory://`, ...), so that training on a cluster reads the stores where they
were uploaded. URLs are read-only: every stage writes to a local or shared file system, because
its resumable writes rely on renames that object stores do not offer (docs/cluster.md).

Credentials and other options of a remote file system come from fsspec's own configuration
(environment variables such as AWS_PROFILE, or `~/.config/fsspec/<protocol>.json`): nothing in
mvpdata's command lines or manifests carries a secret.
"""

from __future__ import annotations

import re
from pathlib import Path

_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*://")

def is_url(x) -> bool:
    """True for a URL with a protocol ('s3://bucket/a.zarr', 'file:///data/a.zarr')."""
    return isinstance(x, str) and bool(_URL.match(x))


def location(x) -> Path | str:
    """A URL (without a trailing '/') as it is, anything else as a Path."""
    if is_url(x):
        return x.rstrip("/") if not x.endswith("://") else x
    return Path(x)


_LOCAL_SCHEMES = ("file", "local")

#: the package fsspec needs for each common protocol (what `pip install` brings it)
_PACKAGES = {"s3": "s3fs (pip install 'mvpdata[cloud]')", "s3a": "s3fs (pip install 'mvpdata[cloud]')",
             "gs": "gcsfs", "gcs": "gcsfs", "az": "adlfs", "abfs": "adlfs", "abfss": "adlfs",
             "http": "aiohttp and requests (pip install aiohttp requests)",
             "https": "aiohttp and requests (pip install aiohttp requests)",
             "hf": "huggingface_hub", "ssh": "paramiko", "sftp": "paramiko"}


def scheme(x) -> str | None:
    """A URL's protocol, lower case ('s3' for 's3://bucket/a.zarr'); None for a path."""
    return str(x).split("://", 1)[0].lower() if is_url(x) else None


def local_path(x) -> Path | None:
    """The local path a location names: a path itself, a `file://` (or `local://`) URL's path as
    fsspec reads it, None for any other URL (an object store, a web server)."""
    if not is_url(x):
        return Path(x)
    if scheme(x) not in _LOCAL_SCHEMES:
        return None
    from fsspec.implementations.local import LocalFileSystem

    return Path(LocalFileSystem._strip_protocol(x))


def canonical(x) -> str:
    """One name for one place: the resolved path of a local store (also when given as file://),
    else the URL. What duplicate and in/out checks compare."""
    p = local_path(x)
    return str(p.resolve()) if p is not None else str(x).rstrip("/")


def _fs(url: str):
    import fsspec

    try:
        return fsspec.core.url_to_fs(url)
    except ImportError as exc:  # the protocol's package (s3fs, gcsfs, aiohttp) is missing
        need = _PACKAGES.get(scheme(url) or "", "the package fsspec names")
        raise ValueError(f"{url}: reading {scheme(url)}:// needs {need} ({exc})") from None
    except ValueError as exc:  # a protocol fsspec does not know
        if "protocol" in str(exc).lower():
            raise ValueError(f"{url}: unknown URL scheme {scheme(url)!r} (fsspec knows file://, s3://, gs://, "
                             "http(s)://, memory://, ...)") from None
        raise ValueError(f"{url}: cannot open this URL ({exc})") from None


def join(loc, name: str) -> Path | str:
    """loc / name, for a Path or a URL."""
    return f"{loc}/{name}" if is_url(loc) else Path(loc) / name


def name(loc) -> str:
    """The last component ('views-0.zarr')."""
    return str(loc).rstrip("/").rsplit("/", 1)[-1] if is_url(loc) else Path(loc).name


def identity(loc) -> str:
    """How a manifest names the store: the absolute local path, or the URL."""
    return str(loc) if is_url(loc) else str(Path(loc).resolve())


def exists(loc) -> bool:
    if not is_url(loc):
        return Path(loc).exists()
    fs, path = _fs(loc)
    return fs.exists(path)


def is_dir(loc) -> bool:
    """A folder; on an object store, a prefix that holds objects."""
    if not is_url(loc):
        return Path(loc).is_dir()
    fs, path = _fs(loc)
    return fs.isdir(path)


def is_file(loc) -> bool:
    if not is_url(loc):
        return Path(loc).is_file()
    fs, path = _fs(loc)
    return fs.isfile(path)


def open_binary(loc):
    """A file opened for reading bytes (a context manager)."""
    if not is_url(loc):
        return open(loc, "rb")
    fs, path = _fs(loc)
    return fs.open(path, "rb")


def read_bytes(loc) -> bytes:
    with open_binary(loc) as f:
        return f.read()


def glob(pattern: str) -> list[Path | str]:
    """The matches of a pattern, sorted: local paths, or URLs with the pattern's protocol."""
    if not is_url(pattern):
        import glob as _glob

        return sorted(Path(p) for p in _glob.glob(pattern))
    fs, path = _fs(pattern)
    # matches are written with the pattern's own prefix (fsspec strips or adds a leading '/')
    head = pattern[:min(pattern.find(c) if c in pattern else len(pattern) for c in "*?[")]
    head = head[:head.rfind("/") + 1]
    fs_head = fs._strip_protocol(head).rstrip("/") + "/"
    out = []
    for p in sorted(fs.glob(path)):
        p = "/" + p.lstrip("/") if fs_head.startswith("/") else p
        out.append(head + p[len(fs_head):] if p.startswith(fs_head) else fs.unstrip_protocol(p))
    return out


def refuse_url_output(out) -> None:
    """The clear error for an output given as a URL (stages write to file systems only)."""
    if re.match(r"^[A-Za-z][A-Za-z0-9+.\-]*:/", str(out)):  # also what pathlib makes of one: s3:/bucket
        raise ValueError(f"{out}: mvpdata writes its outputs to a local or shared file system (its resumable writes "
                         "rename folders, which object stores cannot do); write there, then upload the finished "
                         "store (e.g. `aws s3 sync`), and give its URL to the commands that read it")
