"""Outputs written whole or not at all, and never over a user's own files.

Folders (reports, sweeps, sensitivity tables): files go to a temporary folder beside the target,
which replaces the target in one rename when everything is written; an interrupted or failed
write (exception, SIGINT, SIGTERM turned into an interruption by the CLI) leaves the old folder
as it was and no temporary folder behind. A target that exists must be empty or hold a dualarm
output of the same kind (its marker file with the right schema) and nothing else: each folder
dualarm writes carries a manifest (:data:`MANIFEST`) of every entry in it, and a folder with an
entry the manifest does not list (a file the user added) is refused, naming the entry, before
any work is done, so no command deletes a file it did not write. (A folder written before
manifests existed is judged by its marker alone.) The final swap holds an exclusive lock on
the parent folder, so concurrent writers to one target are serialised.

Files (traces, MJCF, schemas): written to a temporary file in the same folder and renamed over
the target; the temporary is removed on any failure.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from dualarm.errors import ValidationError
from dualarm.inputs import read_json

#: Output kinds: marker file and schema families (any version) of a folder that may be
#: replaced.
KINDS: dict[str, tuple[str, str | tuple[str, ...]]] = {
    # a 3-D report before one schema held both: dualarm.spatial-report/1
    "report": ("report.json", ("dualarm.report/", "dualarm.spatial-report/")),
    # a 3-D sweep before one schema held both: dualarm.scene-sweep/1
    "sweep": ("sweep.json", ("dualarm.sweep/", "dualarm.scene-sweep/")),
    "sensitivity": ("sensitivity.json", "dualarm.sensitivity/"),
    "arm-check": ("arm_check.json", "dualarm.arm-check/"),
    "arm-sensitivity": ("arm_sensitivity.json", "dualarm.arm-sensitivity/"),
    "scene-check": ("scene_check.json", "dualarm.scene-check/"),
    "scene-sensitivity": ("scene_sensitivity.json", "dualarm.scene-sensitivity/"),
}


#: The manifest in every folder dualarm writes: the entries it wrote (relative paths, folders
#: too), read by :func:`check_replaceable` before the folder may be replaced.
MANIFEST = ".dualarm-manifest.json"
MANIFEST_SCHEMA = "dualarm.manifest/1"


def _entries(folder: Path) -> list[str]:
    """Every entry below ``folder`` (files, folders, links; links not followed), as sorted
    relative POSIX paths, the manifest itself left out."""
    out = []
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        out += [(rel / n).as_posix() for n in dirs + files]
    return sorted(e for e in out if e != MANIFEST)


def write_manifest(folder: Path, kind: str) -> None:
    """Write the manifest of ``folder`` (a staged output of ``kind``): what dualarm wrote."""
    doc = {"schema": MANIFEST_SCHEMA, "kind": kind, "entries": _entries(folder)}
    (folder / MANIFEST).write_text(json.dumps(doc, indent=1) + "\n")


@contextmanager
def _locked(folder: Path) -> Iterator[None]:
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def check_parent(path: Path) -> Path:
    """Refuse (:class:`ValidationError`) a ``path`` whose nearest existing ancestor is not a
    folder (it could never be created); that ancestor otherwise."""
    path = Path(path)
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ValidationError(f"{path}: {parent} is not a folder")
            return parent
    return Path(".")


def check_replaceable(out_dir: Path, kind: str) -> None:
    """Refuse (:class:`ValidationError`) an ``out_dir`` that exists and is neither empty nor
    a dualarm output of ``kind``; also a path whose parent is not a folder, the working folder
    or one above it (``--out .``), and (``OSError`` naming it) a folder that could not be
    made there (probed). Read under the parent's lock, so a concurrent writer's swap is never
    seen half done."""
    out_dir = Path(out_dir)
    target, cwd = out_dir.resolve(), Path.cwd().resolve()
    if target == cwd or target in cwd.parents:
        raise ValidationError(
            f"{out_dir}: the working folder or a folder above it; refusing to replace it: "
            "give a folder inside it"
        )
    parent = check_parent(out_dir)
    if out_dir.parent.is_dir():
        with _locked(out_dir.parent):
            _check_replaceable(out_dir, kind)
    else:
        _check_replaceable(out_dir, kind)
    try:  # the folder can be made where it goes: probed before any work, removed at once
        os.rmdir(tempfile.mkdtemp(prefix=f".{target.name}.probe-", dir=parent))
    except OSError as e:
        raise named(e, out_dir) from None


def _check_replaceable(out_dir: Path, kind: str) -> None:
    if not out_dir.exists():
        return
    if not out_dir.is_dir():
        raise ValidationError(f"{out_dir}: exists and is not a folder; refusing to replace it")
    if not any(out_dir.iterdir()):
        return
    marker, families = KINDS[kind]
    schema = families if isinstance(families, str) else families[0]
    try:
        doc = read_json(out_dir / marker, f"dualarm {kind} marker")
        ok = str(doc.get("schema", "")).startswith(families)
    except ValueError:
        ok = False
    if not ok:
        raise ValidationError(
            f"{out_dir}: not empty and not a dualarm {kind} folder (no {marker} with schema "
            f"{schema}N); refusing to replace it: give a new or empty folder"
        )
    if not (out_dir / MANIFEST).exists():
        return  # written before manifests: its marker is all there is to go by
    try:
        listed = read_json(out_dir / MANIFEST, "dualarm output manifest")
        entries = listed["entries"] if listed.get("schema") == MANIFEST_SCHEMA else None
    except (ValueError, KeyError, AttributeError, TypeError):
        entries = None
    if not isinstance(entries, list):
        raise ValidationError(
            f"{out_dir / MANIFEST}: not a dualarm manifest ({MANIFEST_SCHEMA}); refusing to "
            "replace the folder: give a new or empty folder"
        )
    foreign = sorted(set(_entries(out_dir)) - set(map(str, entries)))
    if foreign:
        more = f" and {len(foreign) - 1} more" if len(foreign) > 1 else ""
        raise ValidationError(
            f"{out_dir}: holds {foreign[0]!r}{more}, which dualarm did not write there; "
            "refusing to replace the folder: move your files out or give a new or empty folder"
        )


def _umask() -> int:
    """The process umask (read by setting and restoring it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def new_stage(out_dir: Path) -> Path:
    """A new temporary folder beside ``out_dir`` (created with its parents), with the
    permissions a plain ``mkdir`` would give (the umask)."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))
    tmp.chmod(0o777 & ~_umask())
    return tmp


def commit_stage(tmp: Path, out_dir: Path, kind: str = "report") -> Path:
    """Move the staged folder ``tmp`` into place as ``out_dir`` (the old one, checked again to
    be replaceable, is removed only after the new one is in place)."""
    out_dir = Path(out_dir)
    write_manifest(Path(tmp), kind)
    with _locked(out_dir.parent):
        _check_replaceable(out_dir, kind)
        old = None
        if out_dir.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.old-", dir=out_dir.parent))
            out_dir.rename(old / "x")
        Path(tmp).rename(out_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return out_dir


@contextmanager
def staged_dir(out_dir: Path, kind: str) -> Iterator[Path]:
    """``with staged_dir(out, kind) as tmp:`` write into ``tmp``; on a normal exit it becomes
    ``out``, on any exception (Ctrl-C too) it is removed and ``out`` is untouched."""
    check_replaceable(out_dir, kind)
    tmp = new_stage(out_dir)
    try:
        yield tmp
        commit_stage(tmp, out_dir, kind)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def named(e: OSError, path: Path) -> OSError:
    """``e`` naming ``path`` (the file asked for, not a temporary beside it)."""
    return OSError(e.errno, e.strerror or type(e).__name__, str(path))


def check_writable(path: Path, append: bool = False) -> None:
    """Refuse (``OSError`` naming ``path``) an output file that could not be written, before
    any work: its parent must be a folder in which a file can be created (probed with a
    temporary file, removed at once); with ``append``, an existing ``path`` must open for
    appending (nothing is written to it). A folder at ``path`` is an ``IsADirectoryError``."""
    path = Path(path)
    parent = check_parent(path)  # the nearest existing ancestor holds the new folders
    if path.is_dir():
        raise IsADirectoryError(21, "Is a directory", str(path))
    if append and path.exists():
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_APPEND))
        except OSError as e:
            raise named(e, path) from None
        return
    try:
        fd, name = tempfile.mkstemp(prefix=f".{path.stem}.probe-", dir=parent)
    except OSError as e:
        raise named(e, path) from None
    os.close(fd)
    os.unlink(name)


def write_file_atomic(path: Path, write: Callable[[Path], object]) -> Path:
    """``write(tmp_path)`` into a temporary file beside ``path`` (same suffix), then rename it
    over ``path``; on any failure the temporary is removed and ``path`` is untouched. A
    folder at ``path`` is an :class:`IsADirectoryError`."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(21, "Is a directory", str(path))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    except OSError as e:
        raise named(e, path) from None
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        tmp.chmod(0o666 & ~_umask())
        tmp.replace(path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise named(e, path) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
