"""Run storage for a cluster with no shared disk: a local path or any URI ``pyarrow.fs`` opens
(``s3://bucket/prefix``, ``gs://...``, ``hdfs://...``), as Ray Train's ``storage_path``.

Storage holds the layout of ``results/``: ``<experiment>/<task>/<algo>[+safety]/seed-<n>/``.
A run works in a local folder and pushes its directory after every checkpoint and at the end.
The order keeps the copy in storage consistent whenever the push stops: the new buffer file
first, then the logs (``episodes.csv``, ``scalars.csv``, ``tb/``), then ``checkpoint.pt``, which
names its buffer file and says how many episodes count, then ``done``; a resumed run trims the
logs to its checkpoint, so logs ahead of it are harmless, while a checkpoint ahead of its log
would lose rows. A run that starts, or is retried, on any node pulls its directory from storage
and resumes; a run whose ``done`` is in storage is finished.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from safex_cli.errors import SafexError
from safex_cli.files import fsync

LOGS = ("episodes.csv", "scalars.csv")
# a run's markers: finished, or finished its exploration phase only (``phases = explore``)
DONE, EXPLORED = "done", "explored"
# what a report reads from a run (and ``report --keep-runs`` publishes): not its checkpoints,
# buffers or events
REPORTED = ("config.json", "provenance.json", *LOGS, DONE, EXPLORED)


def finished(run: Path, phases: str) -> bool:
    """Whether the run in ``run`` has played what a run of ``phases`` plays: both phases (DONE),
    or, for a run that stops after it (``phases = explore``), its exploration phase (EXPLORED)."""
    return (run / DONE).exists() or (phases == "explore" and (run / EXPLORED).exists())


def is_uri(text: str) -> bool:
    return "://" in str(text)


class Storage:
    """Files under a root in a ``pyarrow.fs`` file system; paths are '/'-separated and relative."""

    def __init__(self, uri: str):
        try:
            import pyarrow.fs as pafs
        except ImportError:
            raise SafexError(
                "--storage needs pyarrow: install safex with the 'ray' extra."
            ) from None
        self.uri = str(uri)
        try:
            if is_uri(self.uri):
                self.fs, self.root = pafs.FileSystem.from_uri(self.uri)
            else:
                self.fs, self.root = pafs.LocalFileSystem(), str(Path(self.uri).resolve())
        except Exception as e:  # pyarrow's errors for unknown schemes, missing credentials
            raise SafexError(f"--storage {uri} cannot be opened ({e}).") from None
        self._pafs = pafs

    def _path(self, rel: str) -> str:
        return f"{self.root.rstrip('/')}/{rel}" if rel else self.root

    def exists(self, rel: str) -> bool:
        info = self.fs.get_file_info(self._path(rel))
        return info.type != self._pafs.FileType.NotFound

    def files(self, rel: str) -> list[str]:
        """Every file under ``rel``, relative to it."""
        base = self._path(rel)
        if not self.exists(rel):
            return []
        selector = self._pafs.FileSelector(base, recursive=True)
        out = []
        for info in self.fs.get_file_info(selector):
            if info.type == self._pafs.FileType.File:
                out.append(info.path[len(base.rstrip("/")) + 1 :])
        return sorted(out)

    def put(self, local: Path, rel: str) -> None:
        """Upload one file (under a temporary name first, where the file system can rename)."""
        dest = self._path(rel)
        self.fs.create_dir(dest.rsplit("/", 1)[0], recursive=True)
        tmp = dest + ".part"
        with open(local, "rb") as src, self.fs.open_output_stream(tmp) as out:
            shutil.copyfileobj(src, out, 1 << 20)
        self.fs.move(tmp, dest)

    def get(self, rel: str, local: Path) -> None:
        local.parent.mkdir(parents=True, exist_ok=True)
        tmp = local.with_name(local.name + ".part")
        try:
            with self.fs.open_input_stream(self._path(rel)) as src, open(tmp, "wb") as out:
                shutil.copyfileobj(src, out, 1 << 20)
            fsync(tmp)
            os.replace(tmp, local)
        finally:  # gone once renamed; removed if anything, Ctrl-C included, stopped the copy
            tmp.unlink(missing_ok=True)

    def delete(self, rel: str) -> None:
        self.fs.delete_file(self._path(rel))

    def delete_run(self, rel: str) -> None:
        if self.exists(rel):
            self.fs.delete_dir(self._path(rel))

    # --- run directories ------------------------------------------------------------------

    def push_run(self, local: Path, rel: str) -> None:
        """Copy a local run directory to storage, in the order that keeps it consistent."""
        names = sorted(p.relative_to(local).as_posix() for p in local.rglob("*") if p.is_file())
        names = [n for n in names if not n.startswith(".") and not n.endswith((".tmp", ".part"))]
        stored = set(self.files(rel))
        buffers = [n for n in names if n.startswith("buffer-")]
        logs = [n for n in names if n in LOGS or n.startswith("tb/") or n == "config.json"]
        last = [n for n in ("checkpoint.pt", DONE, EXPLORED) if n in names]
        rest = [n for n in names if n not in {*buffers, *logs, *last}]
        for name in [*(b for b in buffers if b not in stored), *rest, *logs, *last]:
            self.put(local / name, f"{rel}/{name}")
        for name in stored:  # buffer files the new checkpoint no longer names, and the
            # half-uploads of a writer killed mid-put (one writer a run: none is this one's)
            if (name.startswith("buffer-") and name not in buffers) or name.endswith(".part"):
                self.delete(f"{rel}/{name}")

    def pull_run(self, rel: str, local: Path) -> bool:
        """Replace the local run directory with storage's copy; False if storage has none."""
        names = self.files(rel)
        if "checkpoint.pt" not in names and DONE not in names:
            return False
        if local.exists():
            shutil.rmtree(local)
        for name in names:
            if not name.endswith(".part"):
                self.get(f"{rel}/{name}", local / name)
        return True

    def pull_logs(self, local: Path) -> int:
        """Copy every run's files that the report reads (``REPORTED``) under ``local``;
        returns the number of runs found."""
        runs = 0
        for name in self.files(""):
            parts = name.rsplit("/", 1)
            if len(parts) == 2 and parts[1] in REPORTED:
                self.get(name, local / name)
                runs += parts[1] == "config.json"
        return runs
