"""JSON Schemas (draft 2020-12) of the files dualarm writes: ``report.json``
(``dualarm.report/3``) and ``sweep.json`` (``dualarm.sweep/2``), and
:func:`conforms`, the
small validator that checks a document against them (the subset of JSON Schema used here:
``type``, ``const``, ``enum``, ``required``, ``properties``, ``additionalProperties``,
``items``). ``report.validate_schema`` and the tests use it; ``dualarm schema report|sweep``
prints them; the committed copies under ``schemas/`` are drift-tested.
"""

from __future__ import annotations

from typing import Any

REPORT_ID = "dualarm.report/3"
SWEEP_ID = "dualarm.sweep/2"

STR = {"type": "string"}
NUM = {"type": "number"}
INT = {"type": "integer"}
BOOL = {"type": "boolean"}
ANY_OBJ = {"type": "object"}
STR_OR_NULL = {"type": ["string", "null"]}


def obj(
    props: dict[str, Any], extra: bool | dict[str, Any] = False, optional: tuple[Any, ...] = ()
) -> dict[str, Any]:
    """An object schema: every property required except ``optional``; ``extra`` the schema of
    other keys (False: none allowed)."""
    return {
        "type": "object",
        "properties": props,
        "required": [k for k in props if k not in optional],
        "additionalProperties": extra,
    }


def document(title: str, props: dict[str, Any], optional: tuple[Any, ...] = ()) -> dict[str, Any]:
    """The schema of a whole file: JSON Schema 2020-12, its ``title``, an :func:`obj`."""
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        **obj(props, optional=optional),
    }


def arr(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


COUNTS = obj({"pass": INT, "warn": INT, "fail": INT, "na": INT}, optional=("na",))
SUMMARY = obj({"verdict": {"enum": ["pass", "fail"]}, "gate": COUNTS, "realism": COUNTS})
WALL_S = {**NUM, "description": "the whole run, s, plots included"}
SUSPECT = {"type": "object", "required": ["parameter", "unit", "model", "mujoco", "relative"]}
CHECK = obj(
    {
        "name": STR,
        "level": {"enum": ["L1", "L2", "L3", "L4"]},
        "value": {"type": ["number", "string"], "description": "non-finite values as strings"},
        "budget": NUM,
        "unit": {**STR, "description": "SI; '1' for a ratio; '' for none"},
        "scenario": STR,
        "detail": STR,
        "kind": {"enum": ["max", "min"]},
        "gate": {**BOOL, "description": "false: a realism check, never changes the verdict"},
        "floor": {"type": ["object", "null"], "description": "the measured floor behind it"},
        "suspects": {"type": ["array", "null"], "items": SUSPECT},
        "severity": {"enum": ["pass", "warn", "fail", "na"], "description": "na: not applicable"},
        "na": {**STR, "description": "why the check does not apply ('' when it does)"},
    },
    optional=("na",),
)
FILE = obj(
    {
        "name": STR,
        "file": {**STR, "description": "relative to where the run started, or the file name"},
        "sha256": STR,
        "content": {"type": ["object", "null"], "description": "the document (model inlined)"},
    }
)

SPATIAL_RUN = obj(
    {
        "name": STR,
        "file": {
            **STR,
            "description": "the 3-D scenario file, relative to where the run started, or its name",
        },
        "scene": {
            **STR,
            "description": "the scene file it ran on, likewise (a shipped scene: its name)",
        },
        "grasp": {"enum": ["point", "rigid"]},
        "internal": {**arr(STR), "description": "the internal wrench's components"},
        "figure": {**STR_OR_NULL, "description": "PNG of the signals (null: no run to draw)"},
        "traces": {**arr(STR), "description": "<name>_<plant>.npz, one per plant"},
        "frames": {**STR_OR_NULL, "description": "PNG of 3-D frames of both plants"},
        "frames_missing": {**STR_OR_NULL, "description": "why no frames were drawn"},
    }
)
REPORT = document(
    "dualarm report.json",
    {
        "schema": {"const": REPORT_ID},
        "suite": STR,
        "created": {**STR, "description": "UTC, ISO 8601"},
        "commit": STR,
        "versions": obj({"dualarm": STR, "mujoco": STR, "numpy": STR, "python": STR}),
        "machine": {"type": "object"},
        "tol_scale": NUM,
        "controller": {**STR, "description": "'scenario', or module:Class of yours"},
        "model": {**FILE, "description": "the planar scenarios' model (absent: none ran)"},
        "scenarios": {**arr(FILE), "description": "the planar scenarios"},
        "wall_s": WALL_S,
        "summary": SUMMARY,
        "checks": arr(CHECK),
        "suspects": arr(
            obj({"scenario": STR, "level": STR, "checks": arr(STR), "ranked": arr(SUSPECT)})
        ),
        "events": {"type": "object", "additionalProperties": arr(ANY_OBJ)},
        "failures": {"type": "object", "additionalProperties": STR},
        "spatial": {
            **obj({"scenarios": arr(SPATIAL_RUN)}),
            "description": "the 3-D scenarios of the run (--suite all, --suite spatial, "
            "--scene): their checks are in checks; their traces, figures and frames in this "
            "folder",
        },
        "artifacts": obj(
            {
                "html": STR,
                "json": STR,
                "png": arr(STR),
                "gif": arr(STR),
                "traces": arr(STR),
            }
        ),
    },
    optional=("model", "spatial"),
)

SAMPLE = obj(
    {
        "index": INT,
        "name": STR,
        "params": ANY_OBJ,
        "scenario": {
            "type": ["object", "null"],
            "description": "the sample's scenario, model inlined (null: a 3-D sample, whose "
            "changes to its scene are in params)",
        },
        "checks": arr(CHECK),
        "l3": {"type": "object", "additionalProperties": {"type": ["number", "string"]}},
        "failure": STR_OR_NULL,
        "wall_s": NUM,
    }
)

SWEEP = document(
    "dualarm sweep.json",
    {
        "schema": {"const": SWEEP_ID},
        "gate": {
            "enum": ["pass", "fail", "interrupted"],
            "description": "fail_rate > max_fail_rate: fail; interrupted: no verdict",
        },
        "verdicts": COUNTS,
        "fail_rate": NUM,
        "max_fail_rate": NUM,
        "base": STR,
        "seed": INT,
        "samples_requested": INT,
        "samples_done": INT,
        "interrupted": BOOL,
        "jobs": INT,
        "scheduler": STR_OR_NULL,
        "wall_s": NUM,
        "pass_rate": {
            "type": "object",
            "additionalProperties": obj(
                {"pass": NUM, "warn": NUM, "fail": NUM, "n": INT, "na": INT},
                optional=("na",),
            ),
        },
        "samples_failed_to_run": arr(obj({"index": INT, "failure": STR_OR_NULL})),
        "worst": arr(
            obj(
                {
                    "index": INT,
                    "name": STR,
                    "score": {
                        "type": ["number", "null"],
                        "description": "largest value/budget; null: did not complete",
                    },
                    "params": ANY_OBJ,
                    "failure": STR_OR_NULL,
                }
            )
        ),
        "results": arr(SAMPLE),
        "controller": {**STR, "description": "'scenario', or module:Class of yours"},
        "threads": {**INT, "description": "samples in this many threads (1: processes)"},
        "levels": {**arr(STR), "description": "a 3-D sweep: the levels each sample ran"},
        "ratio_to_floor": {
            "type": "object",
            "additionalProperties": obj({"min": NUM, "median": NUM, "max": NUM}),
            "description": "a 3-D sweep: per check its value over its floor, over the samples",
        },
        "sample": {
            **INT,
            "description": "--sample K: the one sample of the sweep of seed that ran",
        },
    },
    optional=("threads", "levels", "ratio_to_floor", "sample"),
)

OUTPUTS = {"report": REPORT, "sweep": SWEEP}

_PY = {
    "string": (str,),
    "number": (int, float),
    "integer": (int,),
    "boolean": (bool,),
    "object": (dict,),
    "array": (list,),
    "null": (type(None),),
}


def _is(value: object, typ: str) -> bool:
    if typ in ("number", "integer") and isinstance(value, bool):
        return False
    return isinstance(value, _PY[typ])


def conforms(doc: object, schema: dict[str, Any], path: str = "") -> list[str]:
    """The problems of ``doc`` against ``schema`` (empty when it conforms), each naming the
    JSON path."""
    where = path or "<root>"
    out: list[str] = []
    if "const" in schema and doc != schema["const"]:
        return [f"{where} = {doc!r}, expected {schema['const']!r}"]
    if "enum" in schema and doc not in schema["enum"]:
        return [f"{where} = {doc!r}, expected one of {schema['enum']}"]
    if "type" in schema:
        types = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        if not any(_is(doc, t) for t in types):
            return [f"{where}: expected {' or '.join(types)}, got {type(doc).__name__}"]
    if isinstance(doc, dict):
        props = schema.get("properties", {})
        for k in schema.get("required", []):
            if k not in doc:
                out.append(f"{where}: missing {k}")
        extra = schema.get("additionalProperties", True)
        for k, v in doc.items():
            sub = f"{path}.{k}" if path else k
            if k in props:
                out += conforms(v, props[k], sub)
            elif extra is False:
                out.append(f"{sub}: unknown key")
            elif isinstance(extra, dict):
                out += conforms(v, extra, sub)
    if isinstance(doc, list) and "items" in schema:
        for i, v in enumerate(doc):
            out += conforms(v, schema["items"], f"{path}[{i}]")
    return out
