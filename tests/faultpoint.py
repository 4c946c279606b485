"""Run the real ``safex`` command with a fault at one exact point of its file writes.

    python tests/faultpoint.py WHEN GLOB K -- ARGS...

WHEN is where the fault strikes, at the K-th time (1-based) that a file whose name matches GLOB
gets there:

- ``before-rename``: Ctrl-C (KeyboardInterrupt) once the temporary file is whole and flushed
  (its ``fsync``), before it is renamed into place;
- ``after-rename``: Ctrl-C right after the rename onto GLOB, before anything else runs;
- ``kill-before-rename``: SIGKILL at the same point as ``before-rename``: no cleanup runs;
- ``ctrl-c-twice-inside``: two real SIGINTs, sent to itself from inside ``np.savez`` as it
  opens its zip file's first entry, writing a file matching GLOB: the user who presses Ctrl-C
  twice while a checkpoint's replay buffer is being written, a moment a timed signal rarely
  finds.

Nothing is mocked: the files are real, the fault is the signal a user or the system would send,
raised at a point that a timed signal would hit only by luck. Prints nothing of its own; exits
with safex's status (or dies of the SIGKILL).
"""

from __future__ import annotations

import fnmatch
import os
import signal
import sys
from pathlib import Path


def main() -> None:
    when, pattern, k = sys.argv[1], sys.argv[2], int(sys.argv[3])
    assert sys.argv[4] == "--", "usage: faultpoint.py WHEN GLOB K -- ARGS..."
    seen = 0

    def strike(name: str) -> None:
        nonlocal seen
        if not fnmatch.fnmatch(name, pattern):
            return
        seen += 1
        if seen != k:
            return
        if when == "kill-before-rename":
            os.kill(os.getpid(), signal.SIGKILL)
        raise KeyboardInterrupt

    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd: int) -> None:
        real_fsync(fd)
        if when in ("before-rename", "kill-before-rename"):
            strike(Path(os.readlink(f"/proc/self/fd/{fd}")).name)

    def replace(src, dst, *args, **kwargs) -> None:
        real_replace(src, dst, *args, **kwargs)
        if when == "after-rename":
            strike(Path(dst).name)

    os.fsync, os.replace = fsync, replace
    if when == "ctrl-c-twice-inside":
        import zipfile

        import numpy as np

        real_savez, real_entry = np.savez, zipfile._ZipWriteFile.__init__
        inside = False

        def entry(*args, **kwargs):
            # the zip file counts this entry's handle as open from here: a KeyboardInterrupt
            # now leaves ZipFile.close() to fail (what a timed double Ctrl-C once hit)
            nonlocal inside
            if inside:
                inside = False
                os.kill(os.getpid(), signal.SIGINT)
                os.kill(os.getpid(), signal.SIGINT)
            real_entry(*args, **kwargs)

        def savez(file, *args, **kwargs):
            nonlocal inside, seen
            if fnmatch.fnmatch(Path(getattr(file, "name", file)).name, pattern):
                seen += 1
                inside = seen == k
            return real_savez(file, *args, **kwargs)

        np.savez, zipfile._ZipWriteFile.__init__ = savez, entry
    sys.argv = ["safex", *sys.argv[5:]]
    from safex_cli.cli import main as safex

    safex()


if __name__ == "__main__":
    main()
