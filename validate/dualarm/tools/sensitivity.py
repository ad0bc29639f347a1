"""``dualarm sensitivity``: how small a model error the gate catches, and whether it names it.

For each parameter class (one representative number of the model file each, :data:`CLASSES`)
and each side, the number is changed on a ladder of relative sizes (:data:`SIZES`, of the
parameter's scale: ``max(|value|, 0.1)`` for positions and angles) and every level of
``dualarm validate`` runs on the paper scenarios:

``mjcf``
    MuJoCo is generated from the changed model, the Rust side keeps the model file (the
    user's MJCF is off);
``rust``
    the Rust model is changed, MuJoCo is generated from the model file (the model file is off).

Per class and side the table gives the smallest size caught (any gating failure), the level
that caught it at that size, the smallest size each level catches alone, and whether the
report's first suspect (:mod:`dualarm.gate.localize`; L1 reads the compiled model) names the changed
parameter. Output: ``sensitivity.json`` and ``sensitivity.md`` in ``--out`` (default
``reports/sensitivity``), written through a temporary folder renamed into place.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from dualarm.gate.checks import Check
from dualarm.workers import run_bounded

SCHEMA = "dualarm.sensitivity/1"

#: (class, the parameter of :func:`dualarm.gate.localize.parameters` that represents it).
CLASSES = [
    ("link mass", "arm 1 link 1 mass"),
    ("link length", "arm 1 link 2 length"),
    ("link inertia", "arm 2 link 3 inertia"),
    ("base position", "arm 2 base x"),
    ("base angle", "arm 1 base angle"),
    ("object mass", "object mass"),
    ("object inertia", "object inertia"),
    ("object half_length", "object half_length"),
    ("K_stiff", "K_stiff"),
    ("D_stiff", "D_stiff"),
    ("pad mass", "pad mass"),
    ("delta_0", "delta_0"),
]
SIDES = ("mjcf", "rust")
SIZES = (1e-4, 1e-3, 1e-2)
#: Which L1 compiled-parameter rows of a pad (``pad <i> <row>``, every pad) name which model
#: parameter.
_L1_PAD_ROWS = {
    "K_stiff": "K_stiff",
    "D_stiff": "D_stiff",
    "mass": "pad mass",
    "half_length": "object half_length",
    "delta_0": "delta_0",
}


def _names(suspect: str, param: str) -> bool:
    """Whether a suspect's label names model parameter ``param``."""
    words = suspect.split(" ")
    if len(words) == 3 and words[0] == "pad" and words[1].isdigit():
        return _L1_PAD_ROWS.get(words[2], suspect) == param
    return suspect == param


def run_case(task: tuple[Any, ...]) -> dict[str, Any]:
    """One (scenario file, class, side, size): plain data in, plain data out."""
    scen_file, cls, label, side, size = task
    import dualarm
    from dualarm.gate import localize
    from dualarm.gate.checks import load_tolerances
    from dualarm.suite import scenario_checks, suspect_groups

    s = dualarm.load_scenario(scen_file)
    p = next(q for q in localize.parameters(s.model) if q.label == label)
    wrong = localize.perturbed(s.model, p, size * p.scale, file=f"<{label} {size:+g}>")
    out = {"scenario": s.name, "class": cls, "parameter": label, "side": side, "size": size}
    t0 = time.perf_counter()
    try:
        if side == "mjcf":
            checks, _ = scenario_checks(s, ["pads"], load_tolerances(), 1.0, mujoco_model=wrong)
        else:
            sw = s.with_model(wrong, f"<{label} {size:+g}>")
            checks, _ = scenario_checks(sw, ["pads"], load_tolerances(), 1.0, mujoco_model=s.model)
        fails = [c for c in checks if c.gating_failure]

        def ratio(c: Check) -> float:
            b = abs(c.budget)
            v = float(c.value)
            if c.kind == "min":
                return b / v if v > 0 else math.inf
            return v / b if b > 0 else math.inf

        out["caught"] = bool(fails)
        out["levels"] = sorted({c.level for c in fails})
        out["worst"] = max(fails, key=ratio).name if fails else None
        groups = suspect_groups(checks)
        out["suspects"] = {g["level"]: g["ranked"][0]["parameter"] for g in groups if g["ranked"]}
        out["named"] = {lvl: _names(sp, label) for lvl, sp in out["suspects"].items()}
        first = groups[0]["ranked"][0]["parameter"] if groups and groups[0]["ranked"] else None
        out["named_first"] = bool(first and _names(first, label))
        out["error"] = None
    except Exception as e:  # a case that cannot run is reported, not a crash
        out.update(caught=False, levels=[], worst=None, suspects={}, named={}, named_first=False)
        out["error"] = f"{type(e).__name__}: {e}"
    out["wall_s"] = time.perf_counter() - t0
    return out


def summarize(cases: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (scenario, class, side): smallest size caught overall and per level, the
    level(s) at that size, and whether the first suspect named the parameter there."""
    rows = []
    keys = sorted({(c["scenario"], c["class"], c["side"]) for c in cases})
    for key in keys:
        cs = sorted(
            (c for c in cases if (c["scenario"], c["class"], c["side"]) == key),
            key=lambda c: c["size"],
        )
        caught = [c for c in cs if c["caught"]]
        first = caught[0] if caught else None
        per_level = {}
        for lvl in ("L1", "L2", "L3", "L4"):
            hit = [c["size"] for c in cs if lvl in c["levels"]]
            per_level[lvl] = min(hit) if hit else None
        rows.append(
            {
                "scenario": key[0],
                "class": key[1],
                "side": key[2],
                "parameter": cs[0]["parameter"],
                "smallest_caught": first["size"] if first else None,
                "caught_by": first["levels"] if first else [],
                "worst_check": first["worst"] if first else None,
                "per_level": per_level,
                "named_first": first["named_first"] if first else False,
                "named_by_level": first["named"] if first else {},
                "named_first_at_1pct": next(
                    (c["named_first"] for c in cs if c["size"] == 1e-2 and c["caught"]), False
                ),
                "dynamic_named_at_1pct": next(
                    (
                        c["named"].get("L3", c["named"].get("L2"))
                        for c in cs
                        if c["size"] == 1e-2 and ("L2" in c["named"] or "L3" in c["named"])
                    ),
                    None,
                ),
                "errors": [c["error"] for c in cs if c["error"]],
            }
        )
    return rows


def markdown(doc: dict[str, Any]) -> str:
    """The table as Markdown."""

    def pct(x: float | None) -> str:
        return "not caught" if x is None else f"{x * 100:g} %"

    state = (
        f"INTERRUPTED: {len(doc['cases'])} of {doc['cases_requested']} cases; the rows are "
        "incomplete, "
        if doc.get("interrupted")
        else ""
    )
    lines = [
        f"# dualarm sensitivity ({state}{doc['created']}, {doc['wall_s']:.0f} s)",
        "",
        "Smallest relative change of one model number (of `max(|value|, 0.1)` for positions and "
        "angles) that fails the gate, on each side; the level that caught it; the smallest each "
        "level catches alone; whether the report's first suspect named the parameter "
        "(at the smallest size caught, and at 1 %); and whether the dynamic levels' own ranking "
        "(finite-difference sensitivities of the Rust plant, L3, else L2) names it at 1 % "
        "(`-`: neither caught it there).",
        "",
        "| scenario | class | side | smallest caught | caught by | L1 | L2 | L3 | L4 "
        "| named first | at 1 % | L3/L2 name it at 1 % |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in doc["rows"]:
        pl = r["per_level"]
        lines.append(
            f"| {r['scenario']} | {r['class']} | {r['side']} | {pct(r['smallest_caught'])} | "
            f"{', '.join(r['caught_by']) or '-'} | {pct(pl['L1'])} | {pct(pl['L2'])} | "
            f"{pct(pl['L3'])} | {pct(pl['L4'])} | {'yes' if r['named_first'] else 'no'} | "
            f"{'yes' if r['named_first_at_1pct'] else 'no'} | "
            f"{ {True: 'yes', False: 'no', None: '-'}[r['dynamic_named_at_1pct']] } |"
        )
    t = doc["targets"]
    lines += [
        "",
        f"Every class caught at <= 1 % on either side: {t['all_caught_at_1pct']}. "
        f"Arm and object inertial and kinematic classes at <= 0.1 %: {t['inertial_at_0.1pct']}. "
        f"Right parameter named first at >= 1 %: {t['named_first_rate'] * 100:.0f} % of cases.",
        "",
    ]
    return "\n".join(lines)


def targets(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The targets of the gate (README): every class caught at <= 1 %; the arm and object
    inertial and kinematic classes at <= 0.1 %; the right parameter named first in >= 90 %
    of the single-parameter cases at 1 %."""
    inertial = {
        "link mass",
        "link length",
        "link inertia",
        "base position",
        "base angle",
        "object mass",
        "object inertia",
        "object half_length",
    }
    caught = [r["smallest_caught"] is not None and r["smallest_caught"] <= 1e-2 for r in rows]
    inert = [
        r["smallest_caught"] is not None and r["smallest_caught"] <= 1e-3
        for r in rows
        if r["class"] in inertial
    ]
    named = [r["named_first_at_1pct"] for r in rows]
    return {
        "all_caught_at_1pct": all(caught),
        "inertial_at_0.1pct": all(inert),
        "named_first_rate": sum(named) / max(len(named), 1),
    }


def run(
    scenario_files: list[Path],
    classes: list[Any] = CLASSES,
    sides: tuple[str, ...] = SIDES,
    sizes: tuple[float, ...] = SIZES,
    jobs: int = 1,
    progress: Callable[[str], object] | None = None,
) -> dict[str, Any]:
    """Run every case; returns the document (``rows``, ``cases``, ``targets``)."""
    import datetime

    say = progress or (lambda m: None)
    tasks = [
        (str(f), cls, label, side, size)
        for f in scenario_files
        for cls, label in classes
        for side in sides
        for size in sizes
    ]
    t0 = time.perf_counter()
    cases = []

    def keep(case: dict[str, Any]) -> None:
        cases.append(case)
        say(f"[sensitivity] {len(cases)}/{len(tasks)}")

    interrupted = False
    try:
        if jobs <= 1:
            for t in tasks:
                keep(run_case(t))
        else:
            run_bounded(run_case, tasks, jobs, keep)
    except KeyboardInterrupt:  # SIGINT, or SIGTERM turned into one: keep what finished
        interrupted = True
        say(f"[sensitivity] interrupted: keeping {len(cases)} finished cases")
    cases.sort(key=lambda c: (c["scenario"], c["class"], c["side"], c["size"]))
    rows = summarize(cases)
    return {
        "schema": SCHEMA,
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "scenarios": [str(f) for f in scenario_files],
        "sizes": list(sizes),
        "wall_s": time.perf_counter() - t0,
        "targets": targets(rows),
        "rows": rows,
        "cases": cases,
        "cases_requested": len(tasks),
        "interrupted": interrupted,
    }


def write(doc: dict[str, Any], out_dir: Path) -> Path:
    """``sensitivity.json`` and ``sensitivity.md`` into ``out_dir`` (atomically)."""
    from dualarm.outputs.staging import staged_dir

    out_dir = Path(out_dir)
    with staged_dir(out_dir, "sensitivity") as tmp:
        (tmp / "sensitivity.json").write_text(json.dumps(doc, indent=1) + "\n")
        (tmp / "sensitivity.md").write_text(markdown(doc))
    return out_dir


def print_summary(doc: dict[str, Any], out: TextIO | None = None) -> None:
    """The table, one line per row."""
    out = out or sys.stdout
    print(markdown(doc), file=out)
