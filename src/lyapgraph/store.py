"""Outputs that are safe: atomic, checked before any work, never over what the tool did not
write, and locked while a build writes them.

Everything is written under a temporary sibling name and renamed into place, so a run killed at
any point (SIGKILL included) leaves no half-written output for the next run to trust. Before a
command does any work it checks its output paths (:func:`check_output`): an existing path is
replaced only if it is one of lyapgraph's own outputs of the same kind, and a path that cannot
be written (no such folder, a read-only or virtual file system) is refused up front.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np


class StoreError(ValueError):
    """A stored file or folder is missing or malformed. The message names it."""


class ProofWarning(UserWarning):
    """A stored proof was refused (malformed, or not the proof of its key): it is proved
    anew, never reported."""


def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: Path, text: str) -> None:
    """Write a text file atomically (temp file in the same folder, fsync, rename), with the
    permissions an ordinary new file gets (mkstemp's are 0600)."""
    write_bytes(path, text.encode())


def write_bytes(path: Path, data: bytes) -> None:
    """Write a file atomically, as :func:`write_text` does."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp.", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as err:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise StoreError(f"{path}: cannot write ({err.strerror or err})") from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_json(path: Path, data: Any) -> None:
    """Write JSON atomically."""
    write_text(path, json.dumps(data, indent=1, default=_default, allow_nan=True))


def read_json(path: Path) -> Any:
    """Read a JSON file; a missing or malformed one raises StoreError naming it."""
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except FileNotFoundError:
        raise StoreError(f"{path}: missing") from None
    except NotADirectoryError:
        raise StoreError(f"{path}: missing ({Path(path).parent} is not a folder)") from None
    except OSError as err:
        raise StoreError(f"{path}: cannot read ({err.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise StoreError(f"{path}: not valid JSON ({str(err)[:80]})") from None


def read_json_object(path: Path) -> dict[str, Any]:
    """:func:`read_json` of a file whose top level must be an object."""
    d = read_json(path)
    if not isinstance(d, dict):
        raise StoreError(f"{path}: expected a JSON object at the top level, got "
                         f"{type(d).__name__}")
    return d


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux renameat2 with RENAME_EXCHANGE): a kill at any
    instant leaves each name holding one of the two folders. -> False where the system or
    the file system does not offer it."""
    import ctypes
    import ctypes.util
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                   ctypes.c_uint]
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    if fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0:
        return True
    if ctypes.get_errno() in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()), str(b))


def recover(path: Path) -> None:
    """Undo what a kill left of an earlier :func:`atomic_dir` at ``path``: where the path is
    gone and the old copy waits under its temporary name, the old copy goes back (only
    systems without an atomic exchange take the two-rename route that can leave this); then
    every temporary leftover of the path is removed."""
    path = Path(path)
    if not path.parent.is_dir():
        return
    olds = sorted(p for p in path.parent.glob(f".{path.name}.old.*") if p.is_dir())
    if not path.exists() and not path.is_symlink():
        for old in olds:
            inner = old / "x"
            if inner.exists():
                os.replace(inner, path)
                break
    for p in path.parent.iterdir():
        if p.name.startswith(f".{path.name}.tmp.") or p.name.startswith(f".{path.name}.old."):
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() and not p.is_symlink() \
                else p.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_dir(path: Path) -> Iterator[Path]:
    """Yield a temporary folder; on success it replaces ``path`` whole, on error it is removed.

    The replacement is one atomic exchange where the system offers it, so a kill at any
    instant leaves the old or the new folder at ``path``; elsewhere it is two renames, and a
    kill between them is undone by :func:`recover`, which runs first (it also removes the
    leftovers of earlier killed runs)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    recover(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp.", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())   # mkdtemp makes 0700; the result is an ordinary folder
    try:
        yield tmp
        if path.is_dir() and not path.is_symlink() and _exchange(tmp, path):
            shutil.rmtree(tmp, ignore_errors=True)          # now the old folder
        elif path.exists() or path.is_symlink():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old.", dir=path.parent))
            os.replace(path, old / "x")
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _is_leftover(name: str) -> bool:
    """A temporary name of :func:`write_text` or :func:`atomic_dir`."""
    return name.startswith(".") and (".tmp." in name or ".old." in name)


def clean_stale(folder: Path) -> None:
    """Remove temporary leftovers of runs that were killed mid-write."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    for p in folder.iterdir():
        if _is_leftover(p.name):
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)


# ------------------------------------------------------------------ output checks and locks

MARKER = ".lyapgraph"   # in a folder lyapgraph wrote: {"kind": ...}
LOCK = ".lyapgraph.lock"   # the OS lock of a folder being written (:func:`locked`)


def peek_json(path: Path) -> Any:
    """A JSON file's content, or None when it is missing or not JSON: for telling whether a
    file is lyapgraph's, never for loading it (:func:`read_json` says what is wrong)."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def write_marker(folder: Path, kind: str) -> None:
    """Mark ``folder`` as lyapgraph's output of ``kind`` (what :func:`check_output` trusts)."""
    write_json(Path(folder) / MARKER, {"kind": kind})


def marker_kind(folder: Path) -> str | None:
    d = peek_json(Path(folder) / MARKER)
    return d.get("kind") if isinstance(d, dict) else None


def _writable_ancestor(path: Path) -> None:
    """Refuse a path whose nearest existing ancestor is not a folder a file can be made in
    (probed by making and removing a temporary file: os.access trusts root too much)."""
    anc = path.parent
    while not anc.exists():
        if anc.parent == anc:
            break
        anc = anc.parent
    if not anc.is_dir():
        raise StoreError(f"{path}: cannot write here ({anc} is not a folder)")
    try:
        fd, probe = tempfile.mkstemp(prefix=".lyapgraph-probe.", dir=anc)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        why = {errno.EROFS: "read-only file system", errno.ENOSPC: "no space left"}.get(
            err.errno, err.strerror)
        raise StoreError(f"{path}: cannot write here ({anc}: {why})") from None


def check_output(path: Path, kind: str, folder: bool, ours: Callable[[Path], bool]) -> None:
    """Refuse an output path before any work: one that cannot be written, an existing folder
    where a file goes (or the reverse), or an existing path that is not lyapgraph's own output
    of ``kind`` (``ours(path)`` says; an empty folder is free). Changes nothing."""
    path = Path(path)
    if path.exists() or path.is_symlink():
        if folder and not path.is_dir():
            raise StoreError(f"{path}: exists and is not a folder; refusing to replace it")
        if not folder and not path.is_file():
            raise StoreError(f"{path}: exists and is not a file; refusing to replace it")
        if not (folder and not any(path.iterdir())) and not ours(path):
            what = "folder" if folder else "file"
            raise StoreError(f"{path}: an existing {what} that lyapgraph did not write as a "
                             f"{kind}; refusing to replace it (choose another path)")
        target = path if folder else path.parent
        _writable_ancestor(target / "x")
    else:
        _writable_ancestor(path)


def folder_of_kind(kind: str, names: frozenset[str] = frozenset()) -> Callable[[Path], bool]:
    """``ours`` for a folder: marked as ``kind``, or (written before markers) holding only
    ``names`` and temporary leftovers, at least one of them there."""
    def ours(p: Path) -> bool:
        if marker_kind(p) == kind:
            return True
        entries = [e.name for e in p.iterdir() if not _is_leftover(e.name)]
        return bool(names) and bool(entries) and set(entries) <= names
    return ours


def json_with_keys(*keys: str) -> Callable[[Path], bool]:
    """``ours`` for a JSON file: an object holding all of ``keys``."""
    def ours(p: Path) -> bool:
        d = peek_json(p)
        return isinstance(d, dict) and all(k in d for k in keys)
    return ours


@contextlib.contextmanager
def locked(folder: Path, what: str) -> Iterator[None]:
    """Hold an exclusive OS lock on ``folder/LOCK`` while the block runs. A second
    holder is refused with the first one's pid; the lock dies with its process, so a killed
    run never leaves it behind."""
    import fcntl
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            raise StoreError(f"{folder}: {what} is already running there (process {holder} "
                             f"holds {path.name}); wait for it or use another folder") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)
