"""Files that survive their writers: one writer per output, writes that fail cleanly.

- :func:`exclusive` holds an OS lock (``flock``) on an output (a run directory, a demonstration
  file, a model) for as long as a command works on it. The lock dies with its process, so a
  killed run leaves no stale lock; a second process is refused at once, naming the holder.
- :func:`writing` turns any failed write (a full disk, a vanished folder) into one sentence
  naming the file and the cause, and removes the temporary files of that write on any exit that
  is not a clean one (Ctrl-C and ``SystemExit`` included, re-raised unchanged).
- :func:`replacing` writes a file under a temporary name, flushes it to disk and renames it into
  place; until the rename the temporary is removed on any exit, after it nothing is. Ctrl-C and
  SIGTERM are held for the write (:func:`signals_held`): they take effect once it is whole.
- :func:`atomic_write` writes a small file that way; :func:`remove_stale` clears the temporary
  files a SIGKILL left behind.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import io
import os
import shutil
import signal
import threading
from collections.abc import Iterator
from pathlib import Path

from safex_cli.errors import SafexError


class Busy(SafexError):
    """Another process holds the output this one would write."""


def lock_path(target: Path) -> Path:
    """The lock file of an output: a hidden file beside it (``.seed-0.lock``), so that
    replacing the output (``--force``) never removes the lock that guards it."""
    target = Path(target)
    return target.parent / f".{target.name}.lock"


@contextlib.contextmanager
def exclusive(target: Path) -> Iterator[None]:
    """Hold the exclusive lock of ``target`` for the block; refuse at once if another has it.
    The lock file goes with the lock (and the folders made for it, where still empty), on any
    exit but SIGKILL: a refusal or an interrupt leaves nothing behind."""
    path = lock_path(target)
    new_dirs = [p for p in [path.parent, *path.parent.parents] if not p.exists()]
    while True:
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except FileNotFoundError:  # another's release removed the empty folder just now
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise Busy(
                f"{target} is in use by process {holder}: wait for it to finish, or stop it, "
                "before starting another on the same output."
            ) from None
        try:  # the holder before us may have removed the file we opened: lock the one there
            if os.fstat(fd).st_ino == os.stat(path).st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)  # while still held: a process that opened it retries on the new one
        os.close(fd)  # releases the lock
        for folder in new_dirs:  # innermost first; a folder the work filled stays
            with contextlib.suppress(OSError):
                folder.rmdir()


def failure(path: Path, e: BaseException) -> SafexError:
    """One sentence for a failed write of ``path``."""
    path = Path(path)
    if isinstance(e, OSError) and e.errno is not None:
        cause = os.strerror(e.errno)
    else:  # torch.save and h5py report a full disk in their own words
        cause = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
        with contextlib.suppress(OSError):
            if shutil.disk_usage(_existing(path)).free < 1 << 20:
                cause = os.strerror(errno.ENOSPC)
    return SafexError(f"Could not write {path}: {cause.rstrip('.')}.")


def _existing(path: Path) -> Path:
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


@contextlib.contextmanager
def writing(path: Path, *temporaries: Path) -> Iterator[None]:
    """Turn a failed write of ``path`` into a :class:`SafexError`; on any exit from the block
    but a clean one (a failed write, Ctrl-C, ``SystemExit``) remove ``temporaries``, files that
    nothing has committed yet. Exceptions other than a failed write go on unchanged."""
    try:
        yield
    except BaseException as e:
        for tmp in temporaries:
            with contextlib.suppress(OSError):
                Path(tmp).unlink(missing_ok=True)
        if isinstance(e, (OSError, RuntimeError)) and not isinstance(e, SafexError):
            raise failure(path, e) from e
        raise


class Replacement:
    """The write of one file through a temporary beside it (see :func:`replacing`)."""

    def __init__(self, path: Path, tmp: Path):
        self.path, self.tmp = path, tmp
        self._inode: int | None = None

    @property
    def committed(self) -> bool:
        """Whether ``path`` is the new file: true from the moment of the rename, however the
        block was left (an interrupt may land right after the rename, before any flag is set)."""
        if self._inode is None:
            return False
        try:
            return os.stat(self.path).st_ino == self._inode
        except OSError:
            return False


HELD = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the block, then deliver them to the handlers before it.

    A library's writer (``np.savez``'s zip file, ``torch.save``) is not safe to interrupt: a
    KeyboardInterrupt raised inside it leaves its own cleanup to fail with an unrelated error
    (a traceback, not a clean stop). Writes are short, so a signal waits for the end of one.
    Each signal is delivered, in the order they came (a second Ctrl-C still stops at once);
    nested blocks pass theirs to the outer one. Off the main thread, where no handler can be
    set, it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    # a handler set outside Python (getsignal gives None) could not be put back: not held
    held = [sig for sig in HELD if signal.getsignal(sig) is not None]
    old = {sig: signal.signal(sig, lambda s, _: pending.append(s)) for sig in held}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        for sig in pending:  # raise_signal runs the restored handler before it returns
            signal.raise_signal(sig)


@contextlib.contextmanager
def replacing(path: Path, tmp: Path | None = None) -> Iterator[Replacement]:
    """Write ``path`` through a temporary file: the block writes ``.tmp`` (``<name>.tmp``
    unless given); on a clean exit it is flushed to disk and renamed onto ``path``, and the
    folder is flushed. A failed write becomes one sentence; on any exit before the rename,
    Ctrl-C included, the temporary is removed and ``path`` is as it was. A signal that comes
    during the write takes effect after it (:func:`signals_held`)."""
    path = Path(path)
    w = Replacement(path, Path(tmp) if tmp is not None else path.with_name(path.name + ".tmp"))
    with signals_held(), writing(path, w.tmp):
        yield w
        fsync(w.tmp)
        w._inode = os.stat(w.tmp).st_ino  # before the rename: committed is exact around it
        os.replace(w.tmp, path)
        w.tmp.unlink(missing_ok=True)  # a rename between two links of one file leaves both
        fsync(path.parent)


def fsync(path: Path) -> None:
    """Flush a file (or a folder's entries) to disk, so that a rename never outruns its data."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` through a temporary file renamed into place."""
    with replacing(path) as w:
        w.tmp.write_bytes(data.encode() if isinstance(data, str) else data)


TEMPORARY = ("*.tmp", "*.tmp.*", "*.partial", "*.part", "*.labelling")


def remove_stale(folder: Path) -> None:
    """Remove the temporary files a killed writer left in ``folder`` (a SIGKILL runs no
    cleanup); call it only while no process writes there (its lock held, its writers dead)."""
    for pattern in TEMPORARY:
        for tmp in Path(folder).glob(pattern):
            if tmp.is_file():
                tmp.unlink(missing_ok=True)


def write_rows(path: Path, header: list[str], lines: list[str]) -> None:
    """Write CSV ``lines`` (text, its header first) to ``path`` atomically, under ``header``:
    unchanged where their header is ``header``, else read by column name, a column they lack
    left empty and one ``header`` lacks dropped (how a log an older safex began is resumed)."""
    if not lines or next(csv.reader(lines[:1])) == header:
        atomic_write(path, "".join(lines) if lines else "")
        return
    text = io.StringIO()  # csv's own line ends, as RowLog writes them
    writer = csv.DictWriter(text, header, restval="", extrasaction="ignore")
    writer.writeheader()
    writer.writerows(csv.DictReader(lines))
    atomic_write(path, text.getvalue())


def read_rows(path: Path, header: tuple[str, ...]) -> list[dict[str, str]]:
    """The rows of a small CSV record under ``header`` (none where there is no file); one whose
    header is another, or with a row of too few fields, is refused in one sentence."""
    path = Path(path)
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != tuple(header):
            raise SafexError(f"{path}: its columns are not {', '.join(header)}.")
        rows = list(reader)
    for i, row in enumerate(rows, start=2):
        if None in row or any(v is None for v in row.values()):
            raise SafexError(f"{path}: line {i} does not have {len(header)} fields.")
    return rows


class RowLog:
    """A CSV file appended one whole row at a time, on disk at once (no buffering): a row that
    cannot be written whole is taken back, so the file only ever holds whole rows.
    ``header`` is written first when the file is new or empty."""

    def __init__(self, path: Path, header: list):
        self.path = Path(path)
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        if new:
            self.append(header)

    def append(self, row: list) -> None:
        text = io.StringIO()
        csv.writer(text).writerow(row)
        data = text.getvalue().encode()
        size = os.fstat(self._fd).st_size
        try:
            if os.write(self._fd, data) != len(data):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        except OSError as e:
            os.ftruncate(self._fd, size)  # no partial row
            raise failure(self.path, e) from e

    def close(self) -> None:
        os.close(self._fd)


@contextlib.contextmanager
def staged(out: Path) -> Iterator[Path]:
    """A folder to write a set of outputs into, beside ``out`` (``.<name>.partial-<pid>``): on a
    clean exit each file it holds is renamed into its place under ``out`` (subfolders kept), on
    any other the folder goes and ``out`` is as it was. So a command whose outputs depend on one
    another (a report's tables, pages and figures) leaves all of them or none."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir()
    try:
        yield stage
        with signals_held():  # Ctrl-C waits for the renames, which are quick
            for source in sorted(p for p in stage.rglob("*") if p.is_file()):
                target = out / source.relative_to(stage)
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(source, target)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
