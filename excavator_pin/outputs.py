"""Writing results so that nothing is lost or half-written: strict JSON, atomic files, staged folders.

* :func:`json_safe` / :func:`write_json`: JSON that every parser reads. numpy
  numbers and arrays become plain numbers and lists; a non-finite float (NaN,
  +-inf) becomes ``null``, never the invalid tokens ``NaN`` / ``Infinity``.
* :func:`write_text` / :func:`atomic_path`: a file is written to a temporary
  name in its own folder and renamed into place (``os.replace``), so a reader
  or a crash sees the old file or the new one, never a part of one.
* :func:`staged_folder`: an output folder is built in a temporary sibling
  folder (``.NAME.partial-PID``) and swapped into place at the end; a crash or
  signal at any moment leaves the complete old folder or the complete new one.
  On Linux the swap is one atomic ``renameat2(RENAME_EXCHANGE)``; elsewhere two
  renames with SIGINT/SIGTERM blocked in between. A folder that holds files
  this package did not write is never replaced.

This module depends on nothing else of the package but its errors.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import json
import math
import os
import shutil
import signal
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import ExcavatorPinError

__all__ = [
    "OutputError",
    "StagedFolder",
    "atomic_path",
    "json_safe",
    "remove_stale_partials",
    "signals_blocked",
    "staged_folder",
    "write_json",
    "write_text",
]

#: the marker file of an output folder written by excavator-pin (what wrote it)
MARKER = ".excavator-pin"
#: in a staging folder while it is built: the id of the process building it (removed before the commit)
PID_FILE = ".excavator-pin.partial-pid"
#: a staging folder without a :data:`PID_FILE` (an older version's) counts as stale after this long (s)
STALE_AGE = 24 * 3600.0


class OutputError(ExcavatorPinError):
    """An output path cannot be used (exists as the wrong kind, holds foreign files, not writable)."""


def _umask() -> int:
    old = os.umask(0o022)
    os.umask(old)
    return old


def json_safe(x):
    """``x`` with numpy types made plain and non-finite floats replaced by None (JSON ``null``)."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if hasattr(x, "tolist") and not isinstance(x, (str, bytes)):  # numpy array or scalar
        return json_safe(x.tolist())
    if isinstance(x, bool) or x is None or isinstance(x, (int, str)):
        return x
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-serialisable: {type(x).__name__}")


def dumps(data, **kw) -> str:
    """Strict JSON text of ``data`` (see :func:`json_safe`)."""
    return json.dumps(json_safe(data), allow_nan=False, **kw)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``.

    On an exception (a signal included) the temporary file is removed and
    ``path`` is left as it was.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path}: is a folder, expected a file name")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent or ".")
    os.close(fd)
    tmp = Path(tmp)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; a result file is as readable as any other
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | Path, data, indent: int = 2) -> Path:
    """Write strict JSON (no NaN / Infinity; see :func:`json_safe`) atomically."""
    return write_text(path, dumps(data, indent=indent) + "\n")


def _renameat2_exchange():
    """``renameat2(..., RENAME_EXCHANGE)`` from libc, or None where it is not available."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    at_fdcwd, rename_exchange = -100, 2

    def exchange(a: Path, b: Path) -> bool:
        return fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0

    return exchange


@contextlib.contextmanager
def signals_blocked():
    """Hold SIGINT and SIGTERM back while the block runs (they are delivered right after it)."""
    sigs = {signal.SIGINT, signal.SIGTERM}
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    except (AttributeError, ValueError, OSError):  # pragma: no cover - not POSIX
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def check_replaceable(folder: Path, known: Iterable[str] = ()) -> None:
    """Refuse to replace ``folder`` unless it is empty or an output of excavator-pin.

    An output carries the :data:`MARKER` file; an older output without it
    counts when every entry's name is in ``known`` (glob patterns allowed).
    """
    if not folder.exists():
        return
    if not folder.is_dir():
        raise OutputError(f"--out {folder}: exists and is not a folder")
    entries = list(folder.iterdir())
    if not entries or (folder / MARKER).is_file():
        return
    known = list(known)
    foreign = sorted(e.name for e in entries if not any(e.match(k) for k in known))
    if foreign:
        shown = ", ".join(foreign[:5]) + (" ..." if len(foreign) > 5 else "")
        raise OutputError(
            f"--out {folder}: holds files excavator-pin did not write ({shown}); it would be replaced as a "
            "whole, so choose a new or empty folder"
        )


def _alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (True when that cannot be told: such a folder is kept)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):  # another user's process, or no way to ask
        return True
    return True


def remove_stale_partials(out: str | Path, *, now: float | None = None) -> list[Path]:
    """Delete the staging folders ``.OUT.partial-*`` beside ``out`` that a killed run left behind.

    Only folders of this class's own making (the name :class:`StagedFolder` gives them, a real folder, not a
    link) and in nobody's use: the process id recorded in their :data:`PID_FILE` no longer exists, or, without
    that file (an older version's), nothing in them changed for :data:`STALE_AGE`. A folder this cannot
    decide about is kept. Returns the folders removed.
    """
    import time

    out = Path(out).absolute()
    now = time.time() if now is None else now
    removed = []
    for p in out.parent.glob(f".{glob_escape(out.name)}.partial-*"):
        if p.is_symlink() or not p.is_dir() or len(p.name) != len(f".{out.name}.partial-") + 8:
            continue  # mkdtemp's suffix is 8 characters
        try:
            pid_text = (p / PID_FILE).read_text().strip()
        except FileNotFoundError:
            pid_text = None
        except OSError:
            continue
        if pid_text is not None:
            if not pid_text.isdigit() or _alive(int(pid_text)):
                continue
        else:
            try:
                newest = max([p.stat().st_mtime, *(e.stat().st_mtime for e in p.iterdir())])
            except OSError:
                continue
            if now - newest < STALE_AGE:
                continue
        shutil.rmtree(p, ignore_errors=True)
        if not p.exists():
            removed.append(p)
    return removed


def glob_escape(name: str) -> str:
    """``name`` with the glob characters ``*?[`` escaped (for :meth:`Path.glob`)."""
    import glob

    return glob.escape(name)


class StagedFolder:
    """An output folder built in a temporary sibling, swapped into place by :meth:`commit`.

    Args:
        out: the final folder. It may not exist, be empty, or be an earlier
            output of excavator-pin (see :func:`check_replaceable`).
        known: names (glob patterns) an older output without marker may hold.
        marker: text of the marker file (e.g. the command that wrote it).

    Attributes:
        out: the final folder; path: the staging folder to write into (it holds :data:`PID_FILE`, this
            process's id, until the commit); committed: where it went once committed (None before);
        removed_stale: staging folders of ``out`` a killed run had left, removed on creation
            (:func:`remove_stale_partials`).

    Raises:
        OutputError: ``out`` is a file, holds foreign files, or its parent is
            not writable (checked here, before the caller's work starts).
    """

    def __init__(self, out: str | Path, *, known: Iterable[str] = (), marker: str = "") -> None:
        self.out = Path(out)
        self.committed: Path | None = None  # where the staged folder went, once committed
        self.known = list(known)
        self.marker = marker
        check_replaceable(self.out, self.known)
        parent = self.out.absolute().parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.removed_stale = remove_stale_partials(self.out)
            self.path = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.partial-", dir=parent))
            os.chmod(self.path, 0o777 & ~_umask())  # mkdtemp makes 0700
            (self.path / PID_FILE).write_text(f"{os.getpid()}\n")
        except OSError as exc:
            raise OutputError(f"--out {self.out}: cannot create a folder in {parent} ({exc.strerror or exc})") from None

    def commit(self, target: str | Path | None = None) -> Path:
        """Move the staged folder to ``target`` (default ``out``), replacing what was there; returns it."""
        target = Path(target) if target is not None else self.out
        check_replaceable(target, self.known)  # again: it may have changed during the work
        (self.path / MARKER).write_text((self.marker or "excavator-pin output") + "\n")
        with contextlib.suppress(FileNotFoundError):
            (self.path / PID_FILE).unlink()  # the committed folder is nobody's work in progress
        stage = self.path
        with signals_blocked():
            if target.exists():
                exchange = _renameat2_exchange()
                if exchange is None or not exchange(stage.absolute(), target.absolute()):
                    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.absolute().parent))
                    os.replace(target, old / "x")
                    os.replace(stage, target)
                    os.replace(old / "x", stage)
                    old.rmdir()
                # stage now holds the old contents, deleted below
            else:
                os.replace(stage, target)
            self.committed = target
        self.discard()
        return target

    def discard(self) -> None:
        """Delete the staging folder (after a commit: the replaced old contents)."""
        shutil.rmtree(self.path, ignore_errors=True)

    def __enter__(self) -> StagedFolder:
        return self

    def __exit__(self, *exc) -> None:
        self.discard()


@contextlib.contextmanager
def staged_folder(out: str | Path, *, known: Iterable[str] = (), marker: str = "") -> Iterator[Path]:
    """Build an output folder in a temporary sibling and swap it into place at the end.

    Yields the staging folder; on normal exit it replaces ``out`` (see
    :class:`StagedFolder`); on an exception (signals included) it is deleted
    and ``out`` is unchanged.
    """
    with StagedFolder(out, known=known, marker=marker) as st:
        yield st.path
        st.commit()
