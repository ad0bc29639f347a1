"""Traces that describe themselves: the fields, their names and units, and the two file
formats, the same for planar and 3-D runs.

A trace is one row per control period. Its fields are the Rust core's (``dualarm.TRACE_FIELDS``
planar, :data:`SPATIAL_FIELDS` in 3-D: one name per quantity in both; the same names in the
Python dict of :func:`dualarm.simulate` and of the MuJoCo runners, in the ``.npz`` file, in the
CSV header and in the Rust example's CSV), plus what the harness adds for a contact variant
(planar ``cone_use``, ``slip``; 3-D ``delta``, ``cone``). Files:

- ``.npz``: one array per field under its name, ``failure`` (why the run stopped early; empty
  when it ran through) and ``__fields__``: a JSON string with every field's name, units,
  per-column names and meaning, the scenario, the plant, the failure and the contact events
  (slips, separations) of a MuJoCo contact run.
- ``.csv``: one column per component, headed ``name[k] [unit]`` (``t [s]`` for the time),
  values in shortest round-trip form; a planar trace's written by the Rust core.

Anything else is refused (:func:`save`).
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from dualarm import _core

#: The Rust trace fields, in column order: dicts ``name, width, units, rigid_units, scalar, doc``.
TRACE_FIELDS: list[dict[str, Any]] = _core.trace_fields()

#: Fields the harness adds to a MuJoCo contact-variant trace
# (:mod:`dualarm.reference.mujoco_plant`).
EXTRA_FIELDS: list[dict[str, Any]] = [
    {
        "name": "cone_use",
        "width": "2",
        "units": ["1"],
        "scalar": False,
        "doc": "friction-cone use |f_t| / (mu f_n) per contact (Rust: what it would need)",
    },
    {
        "name": "slip",
        "width": "2",
        "units": ["m"],
        "scalar": False,
        "doc": "tip position along the object's face per contact, from the start (rolling + slip)",
    },
]
_BY_NAME = {f["name"]: f for f in TRACE_FIELDS + EXTRA_FIELDS}

#: The 3-D trace fields (the core's ``spatial_trace_fields``, the same vocabulary as
#: :data:`TRACE_FIELDS`): dicts ``name, width, units, rigid_units, scalar, doc``, every field a
#: table (``t`` too, one column); a contact run's ``delta`` and ``cone`` beside them.
SPATIAL_FIELDS: list[dict[str, Any]] = _core.spatial_trace_fields()
#: The 3-D trace fields' earlier names: one name per quantity in both dimensions now.
SPATIAL_RENAMED = {"wrench": "F", "v_i": "V_I", "v_id": "V_Id", "pose_error": "e"}
SPATIAL_EXTRA: list[dict[str, Any]] = [
    {"name": "delta", "width": "2", "units": ["m"], "scalar": False, "doc": "penetration"},
    {"name": "cone", "width": "2", "units": ["1"], "scalar": False, "doc": "friction-cone use"},
]
#: A compiled controller's own diagnostics, in either dimension, when it records some
#: (``dualarm_controller_api.diagnostics``; their names in ``user_names``).
USER_FIELDS: list[dict[str, Any]] = [
    {
        "name": "user",
        "width": "names",
        "units": ["-"],
        "scalar": False,
        "doc": "your compiled controller's own diagnostics, one column per name of "
        "user_names, in its own units",
    },
]
#: Keys of a trace dict that are not arrays.
META_KEYS = ("failure", "scenario", "plant")
FORMATS = (".npz", ".csv")


_SPATIAL_BY_NAME = {f["name"]: f for f in SPATIAL_FIELDS + SPATIAL_EXTRA + USER_FIELDS}
_BY_NAME.update({f["name"]: f for f in USER_FIELDS})


def _table(spatial: bool) -> dict[str, dict[str, Any]]:
    return _SPATIAL_BY_NAME if spatial else _BY_NAME


def unit(name: str, k: int = 0, rigid: bool = False, spatial: bool = False) -> str:
    """Unit of component ``k`` of field ``name`` (``"1"``: dimensionless) in a planar or,
    ``spatial``, a 3-D trace of the point grasp or, ``rigid``, of the rigid grasp (``F`` and
    ``V_I`` hold moments, N m)."""
    f = _table(spatial)[name]
    u = f["rigid_units"] if rigid and f.get("rigid_units") else f["units"]
    result: str = u[min(k, len(u) - 1)]
    return result


def column_names(name: str, width: int, spatial: bool = False) -> list[str]:
    """The column names of a field: ``[name]`` for the time and a planar scalar field, else
    ``name[0] ...``."""
    if name == "t" or _table(spatial)[name]["scalar"]:
        return [name]
    return [f"{name}[{k}]" for k in range(width)]


class Trace(dict[str, Any]):
    """A trace dict (field name -> array, plus ``failure``, ``scenario``, ``plant``) that knows
    its names and units: ``tr["q"]`` is the ``(rows, n)`` array, ``tr.fields`` the field names
    in column order, ``tr.units("phi")`` the units per component, ``tr.failure`` why the run
    stopped early (or None)."""

    @property
    def spatial(self) -> bool:
        """Whether the trace is of a 3-D run (an attitude, no planar angle)."""
        return "quat" in self and "phi" not in self

    @property
    def fields(self) -> list[str]:
        """The array fields present, in column order (Rust fields first)."""
        table = SPATIAL_FIELDS + SPATIAL_EXTRA if self.spatial else TRACE_FIELDS + EXTRA_FIELDS
        return [f["name"] for f in table + USER_FIELDS if f["name"] in self]

    @property
    def failure(self) -> str | None:
        """Why the run stopped early, or None."""
        return self.get("failure") or None

    def width(self, name: str) -> int:
        """Values per row of a field."""
        a = np.asarray(self[name])
        return 1 if a.ndim == 1 else a.shape[1]

    @property
    def rigid(self) -> bool:
        """Whether the trace is of a rigid grasp (planar: six sensor components per row, 3-D:
        twelve, the hands' moments among them)."""
        return "F" in self and self.width("F") == (12 if self.spatial else 6)

    def units(self, name: str) -> list[str]:
        """The unit of each component of a field."""
        return [unit(name, k, self.rigid, self.spatial) for k in range(self.width(name))]

    def columns(self) -> dict[str, str]:
        """Every column name (``q[0]``...) and its unit, in column order."""
        out = {}
        for name in self.fields:
            for k, col in enumerate(column_names(name, self.width(name), self.spatial)):
                out[col] = unit(name, k, self.rigid, self.spatial)
        return out

    def to_dataframe(self) -> Any:
        """The trace as a pandas DataFrame (pandas is optional: ImportError names it), one
        column per component (:meth:`columns`), units in ``df.attrs["units"]``."""
        try:
            import pandas as pd
        except ImportError as e:
            raise ImportError("Trace.to_dataframe needs pandas: pip install pandas") from e
        cols = {}
        for name in self.fields:
            a = np.asarray(self[name], dtype=float).reshape(len(self["t"]), -1)
            for k, col in enumerate(column_names(name, self.width(name), self.spatial)):
                cols[col] = a[:, k]
        df = pd.DataFrame(cols)
        df.attrs["units"] = self.columns()
        df.attrs["failure"] = self.failure
        return df

    def save(self, path: Path) -> None:
        """Write to ``path`` in the format its extension names (:func:`save`)."""
        save(path, self)


def _as_trace(tr: Mapping[str, Any]) -> Trace:
    return tr if isinstance(tr, Trace) else Trace(tr)


def _meta(tr: Mapping[str, Any]) -> dict[str, Any]:
    t = _as_trace(tr)
    fields = [
        {
            "name": n,
            "units": t.units(n),
            "columns": column_names(n, t.width(n), t.spatial),
            "doc": _table(t.spatial)[n]["doc"],
        }
        for n in t.fields
    ]
    return {
        "schema": "dualarm.trace/1",
        "fields": fields,
        **{k: tr.get(k) for k in META_KEYS if isinstance(tr.get(k), str | type(None))},
        "events": list(tr.get("events") or []),
        **({"user_names": list(tr["user_names"])} if "user" in tr else {}),
    }


def save_npz(path: Path, tr: Mapping[str, Any]) -> None:
    """Write a trace, planar or 3-D, as ``.npz``: every array field, ``failure`` and
    ``__fields__`` (names, units)."""
    t = _as_trace(tr)
    names = set(t.fields)
    arrays = {k: np.asarray(v) for k, v in t.items() if isinstance(v, np.ndarray) and k in names}
    arrays["failure"] = np.asarray(t.get("failure") or "")
    arrays["__fields__"] = np.asarray(json.dumps(_meta(t)))
    with open(path, "wb") as fh:  # np.savez on a path would append ".npz" to a temp name
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]  # numpy's stub: kwargs


def save_csv(path: Path, tr: Mapping[str, Any]) -> None:
    """Write a trace as CSV through the Rust core (the Rust example's format)."""
    d = {f["name"]: np.ascontiguousarray(tr[f["name"]], dtype=np.float64) for f in TRACE_FIELDS}
    _core.write_trace_csv(Path(path), d)


def _save_spatial_csv(path: Path, tr: Mapping[str, Any]) -> None:
    """A 3-D trace as CSV: one column per component, ``name[k] [unit]`` (``t [s]``), the
    format of the planar one (:func:`save_csv`)."""
    t = _as_trace(tr)
    names, cols = [], []
    for k in t.fields:
        a = np.asarray(t[k], float).reshape(len(t[k]), -1)
        for c, (col, u) in enumerate(
            zip(column_names(k, a.shape[1], True), t.units(k), strict=True)
        ):
            names.append(f"{col} [{u}]")
            cols.append(a[:, c])
    with open(path, "w", newline="") as fh:
        fh.write(",".join(f'"{n}"' if "," in n else n for n in names) + "\n")
        for row in np.column_stack(cols) if cols else []:
            fh.write(",".join(repr(float(x)) for x in row) + "\n")


def check_format(path: Path) -> str:
    """The format an output path names (``.npz`` or ``.csv``); anything else is a ValueError."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(
            f"{path}: unknown trace format {suffix or '(no extension)'!r}; "
            "expected .npz (arrays with names and units) or .csv (named columns)"
        )
    return suffix


def save(path: Path, tr: Mapping[str, Any]) -> None:
    """Write a trace, planar or 3-D, in the format of the path's extension (``.npz`` or
    ``.csv``)."""
    t = _as_trace(tr)
    if check_format(path) == ".npz":
        save_npz(path, t)
    elif t.spatial:
        _save_spatial_csv(path, t)
    else:
        save_csv(path, t)


def load(path: Path) -> Trace:
    """Read a trace written by :func:`save` (``.npz`` or ``.csv``). A ``.npz`` is untrusted
    input (:mod:`dualarm.inputs`): beyond the size caps, pickled objects, a missing Rust field,
    a non-numeric field or rows of different counts are an :class:`~dualarm.errors.InputError`
    naming the path and the field."""
    path = Path(path)
    if check_format(path) == ".csv":
        return Trace(_load_csv(path))
    from dualarm.errors import InputError
    from dualarm.inputs import check_npz, parse_json

    check_npz(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            tr = {k: z[k] for k in z.files if k != "__fields__"}
            meta_text = str(z["__fields__"]) if "__fields__" in z.files else "{}"
    except ValueError as e:  # pickled (object) arrays, a malformed .npy header
        raise InputError(path, f"not a dualarm trace ({e})") from None
    except (OSError, EOFError, zipfile.BadZipFile) as e:
        raise InputError(path, f"not a readable .npz archive ({e})") from None
    meta = parse_json(meta_text, f"{path}: __fields__", "trace field table")
    if not isinstance(meta, dict):
        raise InputError(path, "__fields__ is not a JSON object: not a dualarm trace")
    spatial = "quat" in tr and "phi" not in tr  # the 3-D table: an attitude, no angle
    if spatial:
        for was, now in SPATIAL_RENAMED.items():  # a 3-D trace written before the shared names
            if was in tr and now not in tr:
                tr[now] = tr.pop(was)
        _check_arrays(path, tr, SPATIAL_FIELDS, SPATIAL_EXTRA + USER_FIELDS)
    else:
        _check_arrays(path, tr, TRACE_FIELDS, EXTRA_FIELDS + USER_FIELDS)
    events = meta.get("events") or []
    if not isinstance(events, list) or not all(_is_event(e) for e in events):
        raise InputError(path, "__fields__.events is not a list of contact events")
    tr["failure"] = str(tr.get("failure", "")) or None
    for k in ("scenario", "plant"):
        if meta.get(k) is not None:
            tr[k] = meta[k]
    if meta.get("events"):
        tr["events"] = meta["events"]
    if "user" in tr:
        names = meta.get("user_names")
        if not (isinstance(names, list) and all(isinstance(n, str) for n in names)
                and tr["user"].ndim == 2 and len(names) == tr["user"].shape[1]):  # fmt: skip
            raise InputError(path, "field 'user' without its user_names in __fields__")
        tr["user_names"] = names
    return Trace(tr)


def _is_event(e: object) -> bool:
    num = (int, float)
    return (
        isinstance(e, dict)
        and isinstance(e.get("kind"), str)
        and isinstance(e.get("contact"), int)
        and all(
            isinstance(e.get(k), num) and not isinstance(e.get(k), bool)
            for k in ("t_start", "t_end")
        )
    )


def _check_arrays(
    path: Path,
    tr: dict[str, Any],
    fields: list[dict[str, Any]] = TRACE_FIELDS,
    extra: list[dict[str, Any]] = EXTRA_FIELDS,
) -> None:
    """Every Rust field (of the planar table, or the 3-D one) present, numeric, with one row
    count (the rows of ``t``); the ``extra`` fields may be absent."""
    from dualarm.errors import InputError

    for f in fields + extra:
        name = f["name"]
        if name not in tr:
            if f in extra:
                continue
            raise InputError(path, f"no field {name!r}: not a dualarm trace")
        a = tr[name]
        if a.dtype.kind not in "fiu" or a.ndim not in (1, 2) or (f["scalar"] and a.ndim != 1):
            raise InputError(
                path,
                f"field {name!r} is not a numeric {'column' if f['scalar'] else 'table'} "
                f"(dtype {a.dtype}, shape {a.shape}): not a dualarm trace",
            )
        if len(a) != len(tr["t"]):
            raise InputError(
                path,
                f"field {name!r} has {len(a)} rows, 't' has {len(tr['t'])}: not a dualarm trace",
            )
    if "failure" in tr and tr["failure"].dtype.kind != "U":
        raise InputError(path, "field 'failure' is not text: not a dualarm trace")


def _load_csv(path: Path) -> dict[str, Any]:
    import io

    from dualarm.errors import InputError
    from dualarm.inputs import MAX_TRACE_BYTES, read_text

    text = read_text(path, "trace CSV", limit=MAX_TRACE_BYTES)
    header = text.split("\n", 1)[0].rstrip("\r").split(",")
    try:
        data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2)
    except ValueError as e:
        raise InputError(path, f"not a dualarm trace CSV ({' '.join(str(e).split())})") from None
    if data.shape[1] != len(header):
        raise InputError(path, f"{data.shape[1]} columns, the header names {len(header)}")
    groups: dict[str, list[int]] = {}
    for i, cell in enumerate(header):
        name = cell.split(" [", 1)[0].split("[", 1)[0]
        groups.setdefault(name, []).append(i)
    tr: dict[str, Any] = {}
    for name, idx in groups.items():
        a = data[:, idx]
        tr[name] = a[:, 0] if _BY_NAME.get(name, {}).get("scalar") else a
    tr["failure"] = None
    return tr


def _units_cell(f: dict[str, Any]) -> str:
    """A field's units for a table: per component, the last repeating (rigid grasp apart)."""
    u = ", ".join(f["units"])
    if f.get("rigid_units"):
        u += f" (rigid: {', '.join(f['rigid_units'])})"
    return u


def markdown() -> str:
    """``docs/traces.md``: every trace field with its unit and meaning (generated from
    :data:`TRACE_FIELDS` and :data:`EXTRA_FIELDS`; a test fails when the file drifts)."""
    rows = [
        "# Trace fields",
        "",
        "Generated from the Rust core's field table (`dualarm.TRACE_FIELDS`, "
        "`rust_core/src/trace.rs`) by `dualarm.outputs.trace.markdown()`; a test fails "
        "when this file drifts. One row per control period; the names are the same in the "
        "Rust `Trace`, the Python dict (`dualarm.Trace`), the `.npz` file and the CSV header. "
        "Stacked fields are arm 1 then arm 2; a CSV column is `name[k] [unit]` (`t [s]` and "
        "`residual [m]` for the scalar fields). Unit `1`: dimensionless.",
        "",
        "| field | columns | unit | what it holds |",
        "|---|---|---|---|",
    ]
    for f in TRACE_FIELDS:
        rows.append(f"| `{f['name']}` | {f['width']} | {_units_cell(f)} | {f['doc']} |")
    rows += [
        "",
        "The MuJoCo runner adds, for the `contact` variant (and the Rust trace it is compared "
        "with):",
        "",
        "| field | columns | unit | what it holds |",
        "|---|---|---|---|",
    ]
    for f in EXTRA_FIELDS:
        rows.append(f"| `{f['name']}` | {f['width']} | {', '.join(f['units'])} | {f['doc']} |")
    rows += [
        "",
        "Besides the arrays: `failure` (why the run stopped early, with the time; empty when it "
        "completed), `scenario`, and for MuJoCo `plant` (`mujoco-pads`, `mujoco-contact`). In "
        "the `.npz` file, `__fields__` holds all of this as JSON (schema `dualarm.trace/1`: "
        "per field its units, column names and meaning).",
        "",
        "## 3-D traces",
        "",
        "The runs of a 3-D scenario (`dualarm validate --suite spatial`; the Rust core's "
        "`SPATIAL_FIELDS`, `rust_core/src/trace.rs`, `dualarm._core.spatial_trace_fields()`) "
        "record these fields, the same on both plants, one row per control period (the `.npz` "
        "files beside the report). A quantity has one name in both dimensions: `F` (the hands' "
        "forces or wrenches on the object), `V_I` and `V_Id` (the internal force or wrench and "
        "its setpoint), `e` (the object's pose error). 3-D traces written before these names "
        "were shared called them `wrench`, `v_i`, `v_id` and `pose_error`; "
        "`dualarm.outputs.trace.load` reads them under the new names.",
        "",
        "Both dimensions run in the core's one loop (`rust_core/src/run.rs`): a run that stops "
        "early (a refused control step, a MuJoCo warning or error, the divergence test: a joint "
        "rate beyond 100 rad/s or a pose error the grasp holds beyond 0.5 m or rad; a 3-D point "
        "grasp's spin about the line through the hands is free and not tested) keeps the rows "
        "up to its stop, and its trace dict says why in `failure` (absent from a 3-D run that "
        "completed). A 3-D trace file is written as a planar one (`.npz` with `failure` and "
        "`__fields__`, the units per column; `.csv` headed `name[k] [unit]`). The report's "
        "`L3 run completed` check then fails, naming each run that stopped.",
        "",
        "| field | columns | unit | what it holds |",
        "|---|---|---|---|",
    ]
    for f in SPATIAL_FIELDS:
        rows.append(f"| `{f['name']}` | {f['width']} | {_units_cell(f)} | {f['doc']} |")
    rows += [
        "",
        "## Your compiled controller's own diagnostics",
        "",
        "A compiled controller that names values to record (`diagnostics` and `record` of "
        "`include/dualarm_controller.h`, `docs/compiled_controllers.md`) adds, in either "
        "dimension and on every plant, one more field, its names in `user_names` (in the "
        "`.npz` file: `__fields__.user_names`). The planar CSV, written by the Rust core, holds "
        "the core's fields only.",
        "",
        "| field | columns | unit | what it holds |",
        "|---|---|---|---|",
    ]
    for f in USER_FIELDS:
        rows.append(f"| `{f['name']}` | {f['width']} | {', '.join(f['units'])} | {f['doc']} |")
    rows.append("")
    return "\n".join(rows)
