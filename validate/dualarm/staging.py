"""Output folders written whole or not at all: files go to a temporary folder beside the
target, which replaces the target in one rename when everything is written (an interrupted or
failed write leaves the old folder as it was and no temporary folder behind)."""

from __future__ import annotations

import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path


def new_stage(out_dir: Path) -> Path:
    """A new temporary folder beside ``out_dir`` (created with its parents)."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))


def commit_stage(tmp: Path, out_dir: Path) -> Path:
    """Move the staged folder ``tmp`` into place as ``out_dir`` (the old one is removed only
    after the new one is in place)."""
    out_dir = Path(out_dir)
    old = None
    if out_dir.exists():
        old = out_dir.with_name(f".{out_dir.name}.old-{os.getpid()}")
        out_dir.rename(old)
    Path(tmp).rename(out_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return out_dir


@contextmanager
def staged_dir(out_dir: Path):
    """``with staged_dir(out) as tmp:`` write into ``tmp``; on a normal exit it becomes
    ``out``, on any exception (Ctrl-C too) it is removed and ``out`` is untouched."""
    tmp = new_stage(out_dir)
    try:
        yield tmp
        commit_stage(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
