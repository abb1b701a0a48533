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
import stat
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


MAX_BYTES = 64 * 2 ** 20    # the largest file lyapgraph reads (a default build's are < 8 MiB)
MAX_DIGITS = 30             # the widest integer a stored file or params may hold
MAX_DEPTH = 64              # the deepest nesting (lyapgraph's own files nest at most 5 deep)


def read_bounded(path: Path, limit: int = MAX_BYTES) -> bytes:
    """A regular file's bytes, refused when larger than ``limit`` (so /dev/zero, a FIFO or a
    huge file cannot hang or exhaust memory); StoreError names the file."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise StoreError(f"{path}: missing") from None
    except NotADirectoryError:
        raise StoreError(f"{path}: missing ({path.parent} is not a folder)") from None
    except OSError as err:
        raise StoreError(f"{path}: cannot read ({err.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise StoreError(f"{path}: not a regular file")
        if st.st_size > limit:
            raise StoreError(f"{path}: {st.st_size / 2 ** 20:.0f} MiB, more than the "
                             f"{limit / 2 ** 20:.0f} MiB lyapgraph reads")
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(limit + 1)
    except OSError as err:
        raise StoreError(f"{path}: cannot read ({err.strerror})") from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise StoreError(f"{path}: more than the {limit / 2 ** 20:.0f} MiB lyapgraph reads")
    return data


def _int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_DIGITS:
        raise _Refused(f"an integer of {len(text.lstrip('-'))} digits (at most {MAX_DIGITS})")
    return int(text)


class _Refused(ValueError):
    pass


def _no_twice(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    d: dict[str, Any] = {}
    for k, v in pairs:
        if k in d:
            raise _Refused(f"key {k[:40]!r} given twice in one object")
        d[k] = v
    return d


def check_plain(data: Any, where: str, depth: int = MAX_DEPTH) -> Any:
    """Refuse parsed data nested deeper than ``depth`` or holding an integer wider than
    MAX_DIGITS digits (a walk without recursion). -> data."""
    stack = [(data, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, bool):
            continue
        if isinstance(v, int) and abs(v) >= 10 ** MAX_DIGITS:
            raise StoreError(f"{where}: an integer of more than {MAX_DIGITS} digits")
        if isinstance(v, (list, tuple, dict)):
            if d > depth:
                raise StoreError(f"{where}: nested more than {depth} deep")
            stack.extend((x, d + 1) for x in (v.values() if isinstance(v, dict) else v))
    return data


def read_json(path: Path, limit: int = MAX_BYTES) -> Any:
    """Read a JSON file, bounded (:func:`read_bounded`; nesting, integer width, a key given
    twice); a missing, oversized or malformed one raises StoreError naming it."""
    data = read_bounded(path, limit)
    try:
        out = json.loads(data.decode("utf-8"), parse_int=_int, object_pairs_hook=_no_twice)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise StoreError(f"{path}: not valid JSON ({str(err)[:80]})") from None
    except _Refused as err:
        raise StoreError(f"{path}: {err}") from None
    except RecursionError:
        raise StoreError(f"{path}: nested more than {MAX_DEPTH} deep") from None
    return check_plain(out, str(path))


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


def is_leftover(name: str) -> bool:
    """A temporary name of :func:`write_text` or :func:`atomic_dir`."""
    return name.startswith(".") and (".tmp." in name or ".old." in name)


def clean_stale(folder: Path) -> None:
    """Remove temporary leftovers of runs that were killed mid-write."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    for p in folder.iterdir():
        if is_leftover(p.name):
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)


# ------------------------------------------------------------------ output checks and locks

MARKER = ".lyapgraph"   # in a folder lyapgraph wrote: {"kind": ..., "command": ...}; in a
                        # JSON file it wrote: the top-level key "lyapgraph" holding the same
LOCK = ".lyapgraph.lock"   # the OS lock of a folder being written (:func:`locked`)


def peek_json(path: Path) -> Any:
    """A JSON file's content, or None when it is missing or not JSON: for telling whether a
    file is lyapgraph's, never for loading it (:func:`read_json` says what is wrong)."""
    try:
        return json.loads(read_bounded(path).decode("utf-8"))
    except (StoreError, ValueError, RecursionError):
        return None


def write_marker(folder: Path, kind: str, command: str | None = None) -> None:
    """Mark ``folder`` as lyapgraph's output of ``kind`` written by ``command`` (what
    :func:`check_output` trusts)."""
    write_json(Path(folder) / MARKER, mark(kind, command))


def mark(kind: str, command: str | None = None) -> dict[str, str]:
    """The marker itself: the kind of output and the command that wrote it."""
    return {"kind": kind, "command": f"lyapgraph {command or kind}"}


def marked(data: dict[str, Any], kind: str, command: str | None = None) -> dict[str, Any]:
    """A JSON object carrying lyapgraph's marker (its first key, "lyapgraph")."""
    return {"lyapgraph": mark(kind, command), **data}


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
    if path.is_symlink():
        raise StoreError(f"{path}: a symbolic link; lyapgraph writes no output over or "
                         f"through a link it did not make (choose another path)")
    if path.exists():
        if folder and not path.is_dir():
            raise StoreError(f"{path}: exists and is not a folder; refusing to replace it")
        if not folder and not path.is_file():
            raise StoreError(f"{path}: exists and is not a file; refusing to replace it")
        # an empty folder is free (one that holds only a lock is being started by a run
        # that the lock then refuses)
        empty = folder and all(e.name == LOCK for e in path.iterdir())
        if not empty and not ours(path):
            what = "folder" if folder else "file"
            raise StoreError(f"{path}: an existing {what} that lyapgraph did not write as a "
                             f"{kind}; refusing to replace it (choose another path)")
        target = path if folder else path.parent
        _writable_ancestor(target / "x")
    else:
        _writable_ancestor(path)


def folder_of_kind(kind: str) -> Callable[[Path], bool]:
    """``ours`` for a folder: it carries lyapgraph's marker for ``kind``. Names and contents
    are never taken as evidence: a folder that merely looks like lyapgraph's is the user's."""
    def ours(p: Path) -> bool:
        return marker_kind(p) == kind
    return ours


def carries_marker(p: Path) -> bool:
    """Whether ``p`` carries a lyapgraph marker of any kind: a marked folder, a JSON object
    with the "lyapgraph" key, an .npz with a "lyapgraph" array (never a guess from names)."""
    if p.is_symlink():
        return False
    if p.is_dir():
        return marker_kind(p) is not None
    if p.suffix == ".npz":
        try:
            with np.load(p) as z:
                return "lyapgraph" in z.files
        except (OSError, ValueError):
            return False
    d = peek_json(p)
    return isinstance(d, dict) and isinstance(d.get("lyapgraph"), dict)


def json_of_kind(kind: str) -> Callable[[Path], bool]:
    """``ours`` for a JSON file: an object whose "lyapgraph" marker names ``kind``."""
    def ours(p: Path) -> bool:
        d = peek_json(p)
        m = d.get("lyapgraph") if isinstance(d, dict) else None
        return isinstance(m, dict) and m.get("kind") == kind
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
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666 & ~_umask())
        except OSError as err:
            if err.errno == errno.ELOOP:
                raise StoreError(f"{path}: a symbolic link; refusing to lock through it") \
                    from None
            raise
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise StoreError(f"{folder}: {what} is already running there (process {holder} "
                             f"holds {path.name}); wait for it or use another folder") from None
        # a holder that was just releasing removed the file: lock the one at the path now
        try:
            same = os.stat(path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        # the lock file goes with its holder (removed while still held, so no other
        # process can hold the removed file and a new one at once)
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        os.close(fd)
