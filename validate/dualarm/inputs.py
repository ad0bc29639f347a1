"""One reader for every input file the harness reads: tolerances, sweep ranges, MJCF, a report's
``report.json``, traces, and the JSON text of scenarios and models it perturbs (the Rust core
reads model and scenario files itself, with the same limits: ``MAX_FILE_BYTES`` in
``rust_core/src/model.rs``).

Every file is untrusted (a report folder is a downloaded CI artifact; a model may come from
anywhere), so each read enforces, and names the path in every refusal
(:class:`~dualarm.errors.InputError`, exit 2 on the command line):

- a size cap (:data:`MAX_BYTES`, 16 MiB; traces :data:`MAX_TRACE_BYTES` on disk and
  uncompressed), read through a bounded read so a device such as ``/dev/zero`` is refused too;
- UTF-8 text (the offset of the first bad byte is named);
- JSON: strict syntax (line and column), no duplicate key in any object (the key is named), no
  nesting deeper than :data:`MAX_DEPTH`;
- traces: a ``.npz`` archive of plain numeric arrays (no pickled objects), every field the
  harness needs present, and one row count.
"""

from __future__ import annotations

import json
import os
import stat
import zipfile
from pathlib import Path
from typing import Any

from dualarm.errors import InputError

#: Largest text file read (bytes): the Rust loaders' ``MAX_FILE_BYTES``.
MAX_BYTES = 16 << 20
#: Largest trace (``.npz``) read, on disk and uncompressed (bytes): a run of the longest
#: scenario the core accepts (1e6 periods, about 60 columns of float64) is 0.5 GB.
MAX_TRACE_BYTES = 1 << 30
#: Deepest nesting of JSON arrays and objects accepted (dualarm's own files nest at most 6).
MAX_DEPTH = 64


def _file_kind(mode: int) -> str:
    """What a non-regular file is, in words."""
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):  # fmt: skip
        if test(mode):
            return name
    return "not a regular file"


def _regular(path: Path, mode: int, what: str) -> None:
    """Refuse ``path`` by name unless ``mode`` (its ``stat``) is a regular file's."""
    if stat.S_ISDIR(mode):
        raise InputError(path, f"is a folder, not a {what}")
    if not stat.S_ISREG(mode):
        raise InputError(path, f"not a regular file ({_file_kind(mode)}): not a {what}")


def regular_if_present(path: Path, what: str) -> None:
    """Refuse ``path`` by name when it exists and is a folder, a FIFO, a device or a socket
    (``stat`` only: nothing is opened); a missing one is left to whoever reads it."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return
    _regular(path, mode, what)


def read_bytes(path: Path, what: str, limit: int = MAX_BYTES) -> bytes:
    """The bytes of ``path`` (a :class:`InputError` naming it when it is missing, unreadable,
    a folder, or larger than ``limit``)."""
    path = Path(path)
    try:
        # opened without blocking (a FIFO would wait for a writer forever), then refused
        # unless it is a regular file: a FIFO or a device is never read
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        with open(fd, "rb") as fh:
            _regular(path, os.fstat(fd).st_mode, what)
            data = fh.read(limit + 1)
    except IsADirectoryError:  # where opening a folder itself fails
        raise InputError(path, f"is a folder, not a {what}") from None
    except OSError as e:
        raise InputError(path, e.strerror or type(e).__name__) from None
    if len(data) > limit:
        raise InputError(path, f"larger than {limit >> 20} MiB: not a {what}")
    return data


def decode(data: bytes, path: Path, what: str) -> str:
    """``data`` as UTF-8 text (a :class:`InputError` naming ``path`` and the first bad byte)."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(
            path, f"not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start}): not a {what}"
        ) from None


def read_text(path: Path, what: str, limit: int = MAX_BYTES) -> str:
    """The UTF-8 text of ``path`` (:func:`read_bytes`, :func:`decode`)."""
    return decode(read_bytes(path, what, limit), path, what)


def _no_duplicates(pairs: list[tuple[str, object]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _Duplicate(k)
        out[k] = v
    return out


class _Duplicate(Exception):
    pass


def _depth(doc: object) -> int:
    """Nesting depth of a parsed JSON value (iterative: no recursion limit)."""
    deepest, stack = 0, [(doc, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict | list):
            deepest = max(deepest, d)
            if d > MAX_DEPTH:
                return d
            stack.extend((x, d + 1) for x in (v.values() if isinstance(v, dict) else v))
    return deepest


class _Constant(Exception):
    pass


def _no_constant(name: str) -> None:
    raise _Constant(name)


def parse_json(text: str, path: Path | str, what: str, finite: bool = False) -> Any:
    """Parse ``text`` (from ``path``) strictly: syntax, duplicate keys, nesting depth; with
    ``finite`` (a file a person writes: a scene), ``NaN`` and ``Infinity`` are not JSON
    either (Python's reader takes them; the files dualarm writes may hold them)."""
    if not text.strip():
        raise InputError(path, f"empty file: not a {what}")
    try:
        if finite:
            doc = json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=_no_constant)
        else:
            doc = json.loads(text, object_pairs_hook=_no_duplicates)
    except _Constant as e:
        raise InputError(path, f"{e.args[0]} is not a JSON number: not a valid {what}") from None
    except _Duplicate as e:
        raise InputError(path, f"duplicate key {e.args[0]!r}: not a valid {what}") from None
    except RecursionError:
        raise InputError(path, f"nested deeper than {MAX_DEPTH} levels: not a {what}") from None
    except json.JSONDecodeError as e:
        raise InputError(
            path, f"not JSON ({e.msg} at line {e.lineno} column {e.colno}): not a {what}"
        ) from None
    if _depth(doc) > MAX_DEPTH:
        raise InputError(path, f"nested deeper than {MAX_DEPTH} levels: not a {what}")
    return doc


def read_json(path: Path, what: str, kind: type | None = dict, finite: bool = False) -> Any:
    """The parsed JSON of ``path`` (:func:`read_text`, :func:`parse_json`, ``finite`` as
    there); with ``kind``, the top level must be of that type (an object by default)."""
    doc = parse_json(read_text(path, what), path, what, finite)
    if kind is not None and not isinstance(doc, kind):
        raise InputError(path, f"top level is a JSON {type(doc).__name__}, expected an object")
    return doc


def check_npz(path: Path, what: str = "dualarm trace") -> None:
    """Refuse a ``.npz`` that is not a zip archive of ``.npy`` members within
    :data:`MAX_TRACE_BYTES` (on disk and uncompressed: no zip bomb is expanded)."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if not path.is_file():
            raise InputError(path, f"not a regular file: not a {what}")
        if size > MAX_TRACE_BYTES:
            raise InputError(path, f"larger than {MAX_TRACE_BYTES >> 20} MiB: not a {what}")
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
    except zipfile.BadZipFile:
        raise InputError(path, f"not a .npz archive: not a {what}") from None
    except OSError as e:
        raise InputError(path, e.strerror or type(e).__name__) from None
    if sum(i.file_size for i in infos) > MAX_TRACE_BYTES:
        raise InputError(
            path, f"expands beyond {MAX_TRACE_BYTES >> 20} MiB uncompressed: not a {what}"
        )
    bad = [i.filename for i in infos if not i.filename.endswith(".npy")]
    if bad:
        raise InputError(path, f"member {bad[0]!r} is not a .npy array: not a {what}")
