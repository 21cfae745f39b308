"""Output files: checked before any work, written under temporary names, renamed when complete.

Every writer writes through :func:`atomic_path`: a hidden temporary file beside the output,
renamed onto it when the writer is done, so a killed run leaves no half-written file. Inside
:func:`committed_together` (a frame's files, the ``shadow`` command's AOVs) the renames wait
until every file of the set is written, and a failure, or an interrupt, in any of them unlinks
them all: a run leaves all its outputs or none of them, and files of an earlier run that it
would have replaced stay as they were.

:func:`check_output` and :func:`check_distinct` refuse, before any work, an output that could not
be written (a folder, a path under a file, a name too long, a device) and two outputs, or an
output and an input, that are one file.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import os
import signal
import stat
import tempfile
import threading
from collections.abc import Iterator

from .errors import MdiCompError, UsageError

# The temporary name adds a dot, a random part and ".tmp" to the output's name.
_TMP_EXTRA = len(".") + 8 + len(".tmp") + 4

_pending: contextvars.ContextVar[_Commit | None] = contextvars.ContextVar("mdi_commit",
                                                                         default=None)


_SIGNALS = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGINT", "SIGHUP")
                 if hasattr(signal, name))


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """SIGTERM, SIGINT and SIGHUP wait until the block is done (a discard or a set's renames
    that a second signal, a farm's kill sent twice, must not cut short), then the first one
    that came is raised again. Only in the main thread (the only one Python signals reach);
    a signal that is ignored (``nohup``) stays ignored."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    previous = {}
    for sig in _SIGNALS:
        old = signal.getsignal(sig)
        if old not in (signal.SIG_IGN, None):
            previous[sig] = signal.signal(sig, lambda signum, frame: came.append(signum))
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        if came:
            signal.raise_signal(came[0])


class _Commit:
    """Temporary files of one set, renamed onto their outputs together (thread-safe: the
    writers of a frame run side by side). Once the set is discarded, a writer that finishes
    late (a thread still running when an interrupt unwound the set) has its file unlinked."""

    def __init__(self):
        self.lock = threading.Lock()
        self.files: list[tuple[str, str]] = []
        self.discarded = False

    def add(self, tmp: str, path: str) -> None:
        with self.lock:
            if not self.discarded:
                self.files.append((tmp, path))
                return
        with contextlib.suppress(OSError):
            os.unlink(tmp)

    def discard(self) -> None:
        with signals_deferred():
            with self.lock:
                files, self.files, self.discarded = self.files, [], True
            for tmp, _ in files:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)

    def rename(self) -> None:
        with signals_deferred():  # a signal does not split the set's renames
            with self.lock:
                files, self.files = self.files, []
            for i, (tmp, path) in enumerate(files):
                try:
                    _replace(tmp, path)
                except BaseException:
                    for rest, _ in files[i + 1:]:
                        with contextlib.suppress(OSError):
                            os.unlink(rest)
                    raise


@contextlib.contextmanager
def committed_together(cancelled=None) -> Iterator[None]:
    """Within the block, :func:`atomic_path` outputs are renamed into place only when the block
    succeeds, all of them; an exception (KeyboardInterrupt, SystemExit included) unlinks them.
    Writers run in other threads join the set when submitted with
    ``contextvars.copy_context().run``; a block inside another joins the outer set.

    ``cancelled``, when given, is asked just before the renames: if it returns True (a Dask
    job interrupted while this task ran), the files are unlinked and MdiCompError raised."""
    if _pending.get() is not None:
        yield
        return
    commit = _Commit()
    token = _pending.set(commit)
    try:
        yield
        if cancelled is not None and cancelled():
            raise MdiCompError("cancelled: the job was interrupted; its files are discarded")
    except BaseException:
        commit.discard()
        raise
    finally:
        _pending.reset(token)
    commit.rename()


@contextlib.contextmanager
def _unlinked_on_failure(tmp: str, path: str) -> Iterator[None]:
    """Unlink ``tmp`` if the block fails; an OSError (a full disk, a quota) becomes one line
    naming the output."""
    try:
        yield
    except BaseException as exc:
        with signals_deferred(), contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise MdiCompError(f"cannot write {path}: {exc.strerror or exc}") from exc
        raise


def _replace(tmp: str, path: str) -> None:
    with _unlinked_on_failure(tmp, path):
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it private; outputs are not
        _refuse_special(path)
        os.replace(tmp, path)


def _refuse_special(path: str) -> None:
    """A device, FIFO or socket at an output's path is not replaced (a rename would)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return
    if stat.S_ISDIR(mode):
        raise MdiCompError(f"cannot write {path}: is a folder")
    if not stat.S_ISREG(mode):
        raise MdiCompError(f"cannot write {path}: exists and is not a regular file")


@contextlib.contextmanager
def atomic_path(path: str) -> Iterator[str]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds
    (inside :func:`committed_together`, when the whole set does).

    The temporary name is hidden and ends in ``.tmp`` (not ``.exr``), so a run killed mid-write
    leaves nothing that a glob for EXRs picks up. Writers given this path must not choose their
    format by extension.
    """
    folder = os.path.dirname(os.path.abspath(path))
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise MdiCompError(f"cannot create output folder {folder}: {exc.strerror}") from exc
    _refuse_special(path)
    base, ext = os.path.splitext(os.path.basename(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{base}{ext}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise MdiCompError(f"cannot write {path}: {exc.strerror or exc}") from exc
    os.close(fd)
    with _unlinked_on_failure(tmp, path):
        yield tmp
    commit = _pending.get()
    if commit is None:
        _replace(tmp, path)
    else:
        commit.add(tmp, path)


@functools.lru_cache(maxsize=1)
def _umask() -> int:
    """The process umask (read once: setting it to read it is not thread-safe)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _name_max(folder: str) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def check_output(flag: str, path: str) -> str:
    """Refuse, before any work, an output that could not be written: an empty path, a folder, a
    path under a file, a name too long for its folder (with the temporary name's extra), an
    existing device or FIFO, a folder that cannot be written. Returns the absolute path."""
    if not path:
        raise UsageError(f"{flag}: empty path")
    full = os.path.abspath(path)
    if os.path.isdir(full):
        raise UsageError(f"{flag} {path}: is a folder")
    if os.path.exists(full) and not os.path.isfile(full):
        raise UsageError(f"{flag} {path}: exists and is not a regular file")
    parent = os.path.dirname(full)
    while not os.path.isdir(parent):
        if os.path.exists(parent):
            raise UsageError(f"{flag} {path}: {parent} is not a folder")
        parent = os.path.dirname(parent)
    for part in full[len(parent):].split(os.sep):
        if len(os.fsencode(part)) + (_TMP_EXTRA if part == os.path.basename(full) else 0) > \
                _name_max(parent):
            raise UsageError(f"{flag} {path}: file name too long")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{flag} {path}: cannot write into {parent}")
    return full


def check_distinct(outputs: list[tuple[str, str]], inputs: list[tuple[str, str]] = ()) -> None:
    """Refuse two outputs, or an output and an input, that are one file: ``(flag, path)``
    pairs (output paths as patterns or files; inputs as files)."""
    seen: dict[str, str] = {}
    for flag, path in inputs:
        if path:
            seen[os.path.realpath(path)] = f"input {flag} {path}"
    for flag, path in outputs:
        if not path:
            continue
        key = os.path.realpath(path)
        if key in seen:
            raise UsageError(f"{flag} {path}: the same file as {seen[key]}")
        seen[key] = f"{flag} {path}"
