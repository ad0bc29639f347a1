"""The keys of the harness's own files (``tolerances.json``, ``sweep_ranges.json``), enforced on
load and turned into JSON Schemas; the model and scenario schemas come from the Rust loader's
tables (:func:`dualarm._core.json_schema`). ``dualarm schema NAME`` prints one; the committed
copies under ``schemas/`` are checked against these definitions by a test.

A spec is a dict ``key -> spec``: a type name (``"number"``, ``"positive"``, ``"nonneg"``,
``"integer"``, ``"bool"``, ``"string"``, ``"pair"``, ``"vec3"``, ``"size3"``, ``"quat"``,
``"vector"``, ``"matrix3"``; every number finite: ``1e999`` reads as infinity and is refused), a
nested dict, or ``Two(dict)``: a list of two to eight objects of that spec (a scene's arms); the
key ``"*"`` matches any other key (scenario names in ``L4``). Every key of a file must be in
its spec.
"""

from __future__ import annotations

import difflib
import json
import math
from collections.abc import Iterable
from typing import Any

from dualarm import _core
from dualarm.errors import ValidationError

_BUDGETS_L1 = {
    k: "positive"
    for k in (
        "tip",
        "tip_angle",
        "J",
        "Jdot_qdot",
        "M",
        "h",
        "W",
        "WB",
        "points",
        "spring",
        "rigid_springs",
        "mass",
        "size",
        "parameters",
    )
}
_L3_SIGNALS = ("object_position", "object_angle", "V_I", "joints", "torques")


def _floor_spec(signals: Iterable[str]) -> dict[str, Any]:
    return {
        "doc": "string",
        "gate": "bool",
        "k": "positive",
        "converged": "positive",
        "V_I_from": "number",
        "abs_min": {s: "positive" for s in signals},
        "ceiling": {s: "positive" for s in signals},
    }


_L4 = {
    "doc": "string",
    "final_position": "positive",
    "final_angle": "positive",
    "V_I_settle_time": "number",
    "V_I_settle": "positive",
    "final_V_I": "positive",
    "min_delta": "number",
    "w_gain_min": "number",
    "w_advantage_min": "number",
    "null_from": "number",
    "null_tracking": "positive",
}

TOLERANCES = {
    "schema": "string",
    "doc": "string",
    "reference": {
        "doc": "string",
        "substeps": "integer",
        "max_substeps": "integer",
        "connect_factor": "positive",
    },
    "L1": {"doc": "string", "n_states": "integer", **_BUDGETS_L1},
    "L2": {
        "doc": "string",
        "duration": "positive",
        "free_arms": _floor_spec(("joints",)),
        "closed_chain": _floor_spec(("joints", "object_position", "object_angle")),
    },
    "L3": {
        "pads": _floor_spec(_L3_SIGNALS),
        "contact": {
            "doc": "string",
            "gate": "bool",
            "V_I_from": "number",
            **{s: "positive" for s in _L3_SIGNALS},
        },
    },
    "L4": {"doc": "string", "default": _L4, "*": _L4},
}

SWEEP_RANGES = {
    "doc": "string",
    **{
        k: "pair"
        for k in (
            "link_mass",
            "link_length",
            "object_mass",
            "K_stiff",
            "D_stiff",
            "pad_mass",
            "delta_0",
            "amplitude",
            "duration",
            "V_Id",
            "gains",
        )
    },
}


class Two(dict[str, Any]):
    """A list of two to :data:`MAX_ARMS` objects of this spec (module doc)."""


#: The most arms a scene may hold: the Rust core's most hands (its per-period buffers are sized
#: for them).
MAX_ARMS: int = _core.MAX_HANDS


#: A 3-D scene of two arms holding one object (:mod:`dualarm.spatial.scene3d`, ``docs/scenes.md``).
SCENE = {
    "name": "string",
    "arms": Two(
        {
            "file": "string",
            "hand": "string",
            "base_pos": "vec3",
            "base_quat": "quat",
            "q_seed": "vector",
        }
    ),
    "object": {
        "mass": "positive",
        "inertia": "matrix3",
        "box": "size3",
        "pos": "vec3",
        "quat": "quat",
    },
    "grasp": {
        "type": "string",
        "hands": Two({"pos": "vec3", "quat": "quat"}),
        "compliance": Two(
            {"k_lin": "positive", "d_lin": "nonneg", "k_rot": "nonneg", "d_rot": "nonneg"}
        ),
        "pad": {"mass": "positive", "inertia": "positive"},
    },
    "gravity": "vec3",
}

SPECS: dict[str, dict[str, Any]] = {
    "tolerances": TOLERANCES,
    "sweep_ranges": SWEEP_RANGES,
    "scene": SCENE,
}

_TYPES: dict[str, dict[str, Any]] = {
    "number": {"type": "number"},
    "positive": {"type": "number", "exclusiveMinimum": 0},
    "nonneg": {"type": "number", "minimum": 0},
    "integer": {"type": "integer", "minimum": 1},
    "bool": {"type": "boolean"},
    "string": {"type": "string"},
    "pair": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
    "vec3": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
    "size3": {
        "type": "array",
        "items": {"type": "number", "exclusiveMinimum": 0},
        "minItems": 3,
        "maxItems": 3,
    },
    "quat": {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4},
    "vector": {"type": "array", "items": {"type": "number"}},
    "matrix3": {
        "type": "array",
        "minItems": 3,
        "maxItems": 3,
        "items": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3},
    },
}


def _ok(value: object, typ: str) -> bool:
    if typ == "number":
        return (
            isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        )
    if typ == "positive":
        return _ok(value, "number") and value > 0  # type: ignore[operator]
    if typ == "nonneg":
        return _ok(value, "number") and value >= 0  # type: ignore[operator]
    if typ == "integer":
        return isinstance(value, int) and not isinstance(value, bool) and value >= 1
    if typ == "bool":
        return isinstance(value, bool)
    if typ == "string":
        return isinstance(value, str)
    if typ in ("vec3", "size3", "quat", "vector"):
        size = {"vec3": 3, "size3": 3, "quat": 4}.get(typ)
        each = "positive" if typ == "size3" else "number"
        return (
            isinstance(value, list)
            and (size is None or len(value) == size)
            and all(_ok(x, each) for x in value)
        )
    if typ == "matrix3":
        return isinstance(value, list) and len(value) == 3 and all(_ok(r, "vec3") for r in value)
    if typ == "pair":
        return (
            isinstance(value, list)
            and len(value) == 2
            and all(_ok(x, "number") for x in value)
            and value[0] <= value[1]
        )
    raise AssertionError(typ)


def check(doc: object, spec: dict[str, Any], file: str, path: str = "") -> None:
    """Raise :class:`ValidationError` ``"<file>: <path>: unknown key; did you mean ..."`` (or a
    wrong type) for the first key of ``doc`` that ``spec`` does not allow."""
    if not isinstance(doc, dict):
        raise ValidationError(f"{file}: {path or '<root>'}: expected an object")
    for key, value in doc.items():
        where = f"{path}.{key}" if path else key
        sub = spec.get(key, spec.get("*"))
        if sub is None:
            near = difflib.get_close_matches(key, [k for k in spec if k != "*"], n=1)
            hint = f"did you mean {near[0]!r}?" if near else f"expected one of {sorted(spec)}"
            raise ValidationError(f"{file}: {where}: unknown key; {hint}")
        if isinstance(sub, Two):
            if not (isinstance(value, list) and 2 <= len(value) <= MAX_ARMS):
                raise ValidationError(
                    f"{file}: {where}: expected a list of 2 to {MAX_ARMS} objects (one per arm)"
                )
            for i, item in enumerate(value):
                check(item, sub, file, f"{where}[{i}]")
        elif isinstance(sub, dict):
            check(value, sub, file, where)
        elif not _ok(value, sub):
            raise ValidationError(f"{file}: {where} = {value!r}: expected {sub}")


def json_schema(name: str) -> dict[str, Any]:
    """The JSON Schema of file ``name``: ``model``, ``scenario`` (from the Rust loader),
    ``tolerances``, ``sweep_ranges`` (the specs above), ``report`` or ``sweep`` (the outputs,
    :mod:`dualarm.outputs.output_schemas`)."""
    if name in ("model", "scenario"):
        result: dict[str, Any] = json.loads(_core.json_schema(name))
        return result
    from dualarm.outputs.output_schemas import OUTPUTS

    if name in OUTPUTS:
        return OUTPUTS[name]
    if name not in SPECS:
        raise ValidationError(f"unknown schema {name!r}; expected one of {', '.join(NAMES)}")

    def conv(spec: dict[str, Any]) -> dict[str, Any]:
        props: dict[str, Any] = {}
        for k, v in spec.items():
            if isinstance(v, Two):
                props[k] = {
                    "type": "array",
                    "minItems": 2,
                    "maxItems": MAX_ARMS,
                    "items": conv(v),
                }
            else:
                props[k] = conv(v) if isinstance(v, dict) else dict(_TYPES[v])
        out: dict[str, Any] = {"type": "object", "additionalProperties": props.pop("*", False)}
        out["properties"] = props
        return out

    s = conv(SPECS[name])
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"dualarm {name} file",
        **s,
    }


NAMES = (
    "model",
    "scenario",
    "tolerances",
    "sweep_ranges",
    "report",
    "sweep",
    "scene",
)
