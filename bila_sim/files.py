"""Writing a file so that a reader never sees half of it: the one temporary-file-then-rename in bila.

An interrupted run (a kill, a full disk, a lost node) must leave either the old file or
the new one, never a truncated one that a resume would take for finished work: what a
resume or a cache reads back (shards, a dataset's manifest and splits, the array cache, clips,
checkpoints and run configurations, exports, run outputs) is written through `replacing`.
"""

from __future__ import annotations

import os
import shutil
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def replacing(path: str | Path, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; when the block ends without an error, make it ``path``.

    The temporary name carries the host and the process (parts on several machines may write
    the same name into one shared folder at once) and ends in ``suffix`` (for writers that
    choose a format by the extension, e.g. ``".npz"``, ``".mp4"``). Without a suffix, the only
    dot after ``path.name`` is the one before ``tmp`` (the host's dots become dashes): torch.save
    names the archive inside a checkpoint after its file up to the last dot, so
    ``best.pt.tmp-HOST-PID`` gives ``best.pt`` on any host and in any process. A file is flushed
    to disk before the rename; a folder is renamed as it is. On an error the temporary is removed
    and ``path`` is left as it was.
    """
    path = Path(path)
    host = socket.gethostname().replace(".", "-")
    tmp = path.with_name(f"{path.name}.tmp-{host}-{os.getpid()}{suffix}")
    try:
        yield tmp
        if tmp.is_file():
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.is_dir():
            shutil.rmtree(tmp)
        elif tmp.exists():
            tmp.unlink()


def is_temporary(path: str | Path) -> bool:
    """Whether ``path`` is a file that `replacing` is still writing (or an interrupted one left)."""
    return ".tmp-" in Path(path).name


def write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through `replacing`."""
    with replacing(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` through `replacing`."""
    write_bytes(path, text.encode("utf-8"))
