"""``dualarm scene-sensitivity SCENE``: planted errors in a scene's MuJoCo model, one at a time,
and whether the gate (L2, else L3) catches them and L2's suspects name them.

For each parameter of :func:`dualarm.spatial.scene_suspects.parameters` (the arms' given by
``--arms``,
every grasp, pad and object parameter), MuJoCo's side is changed by ``--size`` (0.1 % by
default: a mass, inertia, stiffness or damping times ``1 + size``; a centre of mass coordinate
or offset moved by ``size`` of its scale) while the Rust side keeps the file's value; L2 runs
(:mod:`dualarm.spatial.scene_check`) and the suspects
(:class:`dualarm.spatial.scene_suspects.SceneSuspects`)
rank every parameter. Per change:

- **caught**: an L2 check fails, or else an L3 check on a short closed-loop run (the scene's
  RAC scenario cut to :data:`L3_DURATION`, or ``--scenario``);
- **visible**: caught, or the same change made on the Rust side moves the L2 run by at least
  :data:`INVISIBLE` of its budget: the rest cannot be seen at this size and are counted apart,
  never as a miss (a centre of mass on a vertical first joint's axis, the inertias of a link
  that turns about one axis only);
- **named**: the first suspect is the change, or tied with it (its sensitivity indistinguishable
  from the change's in this run: cosine above :data:`SAME`).

``scene_sensitivity.json`` holds every row; ``scene_sensitivity.md`` the table per class.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from os import PathLike
from pathlib import Path
from typing import Any

import numpy as np

#: Two sensitivities this parallel are one parameter for the run (a tie).
SAME = 0.9999
#: The classes of the claim (kinematic offsets are reported but not claimed).
CLAIMED = ("mass", "com", "inertia", "armature", "damping", "grasp", "pad", "object")


def klass(label: str) -> str:
    """The class of a parameter label."""
    if label.startswith("hand"):
        return "grasp"
    if label.startswith("pad"):
        return "pad"
    if label.startswith("object"):
        return "object"
    words = label.split(" ")
    for k in ("mass", "com", "inertia", "offset"):
        if k in words[1:]:
            return k
    return words[-1]  # armature, damping


#: Changes that move the Rust L2 run by less than this share of its budget, and that L3 does
#: not catch either, are invisible at the size planted (counted apart).
INVISIBLE = 0.01
#: L3's run: the scene's RAC scenario cut to this long (s).
L3_DURATION = 1.0


def l3_scenario(
    scene_file: str | PathLike[str], scenario: str | PathLike[str] | None = None
) -> tuple[str, str]:
    """The scenario of the L3 stage: ``scenario`` or the scene's shipped RAC scenario
    (``<scene>_rac.json`` beside it), cut to :data:`L3_DURATION` (motion from 0.1 s to 0.8 s,
    the internal setpoint ramped over 0.2 s): its text and file."""

    f = (
        Path(scenario)
        if scenario
        else Path(scene_file).with_name(Path(scene_file).stem + "_rac.json")
    )
    from dualarm.inputs import read_json

    doc = read_json(f, "3-D scenario file (the L3 stage's)")
    doc["duration"] = L3_DURATION
    doc["trajectory"].update(start=0.1, end=0.8)
    doc["internal"]["ramp"] = 0.2
    return json.dumps(doc), str(f)


def run(
    scene_file: str | PathLike[str],
    size: float = 1e-3,
    arms: tuple[int, ...] = (0,),
    progress: Callable[[dict[str, Any]], object] | None = None,
    scenario: str | PathLike[str] | None = None,
) -> dict[str, Any]:
    """Every planted change of the module doc: the document of ``scene_sensitivity.json``."""
    from dualarm.spatial import scene3d, scene_check, scene_control
    from dualarm.spatial.scene_suspects import SceneSuspects, delta, parameters, plant, vector

    t0 = time.perf_counter()
    scene = scene3d.load_scene(scene_file)
    if max(arms) >= len(scene.files):
        from dualarm.errors import ValidationError

        raise ValidationError(
            f"--arms = {','.join(map(str, arms))}: {scene_file} has {len(scene.files)} arms "
            f"(0 to {len(scene.files) - 1})"
        )
    text3, file3 = l3_scenario(scene_file, scenario)
    duration = 0.05
    nominal = scene_check.l2_checks(scene, duration)
    budgets = {c.name.replace("L2 free chain ", ""): c.budget for c in nominal}
    sus = SceneSuspects(scene, duration, budgets)
    changes = dict(parameters(scene))
    rows = []
    for prm in sus.params:
        label = prm.label
        if label.startswith("arm") and int(label[3]) not in arms:
            continue
        col = sus.cols[label]
        sc_r, arms_r = changes[prm](delta(prm, size))
        rerun = scene_check.rust_run(sc_r, scene_check.DT, duration, arms_r, motion=sus.motion)
        effect = float(np.abs(vector(sus.nominal, rerun, budgets)).max())
        sc, edit = plant(scene, label, size)
        l2_runs: dict[str, Any] = {}  # its MuJoCo run is the one the suspects explain
        checks = scene_check.l2_checks(sc, duration, rust_scene=scene, edit=edit, runs=l2_runs)
        row = {
            "parameter": label,
            "class": klass(label),
            "value": prm.value,
            "unit": prm.unit,
            "effect": effect,
            "caught_l2": any(c.severity == "fail" for c in checks),
            "worst_l2": max((c.value / c.budget for c in checks if c.budget), default=0.0),
            "caught_l3": None,
        }
        if not row["caught_l2"]:
            sides = scene_control.Sides(rust=scene, mujoco=sc, edit=edit)
            c3 = scene_control.l3_checks(sides, text3, file3, "planted")
            row["caught_l3"] = any(c.severity == "fail" for c in c3)
            row["worst_l3"] = max((c.value / c.budget for c in c3 if c.budget), default=0.0)
        row["caught"] = bool(row["caught_l2"] or row["caught_l3"])
        row["visible"] = row["caught"] or effect >= INVISIBLE
        if row["caught"]:
            top = sus.explain(l2_runs["mujoco"], top=3)
            first = top[0]["parameter"] if top else ""
            f = sus.cols.get(first, np.zeros(0))
            cos = (
                abs(float(f @ col)) / float(np.linalg.norm(f) * np.linalg.norm(col))
                if first and np.any(f) and np.any(col)
                else 0.0
            )
            row.update(
                first=first,
                first_relative=top[0]["relative"] if top else None,
                named=first == label or cos >= SAME,
                same_as_first=cos >= SAME and first != label,
                suspects=top,
            )
        rows.append(row)
        if progress:
            progress(row)
    return {
        "schema": "dualarm.scene-sensitivity/2",
        "scene": str(scene_file),
        "l3_scenario": file3,
        "size": size,
        "arms": list(arms),
        "budgets": budgets,
        "wall_s": time.perf_counter() - t0,
        "classes": table(rows),
        "rows": rows,
    }


def table(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per class: changes, visible, caught at L2, caught by the gate (L2 or L3), named first
    (alone or tied) among the caught."""
    out: dict[str, dict[str, Any]] = {}
    for r in rows:
        c = out.setdefault(
            r["class"], {"changes": 0, "visible": 0, "caught_l2": 0, "caught": 0, "named": 0}
        )
        c["changes"] += 1
        c["visible"] += bool(r["visible"])
        c["caught_l2"] += bool(r["caught_l2"])
        c["caught"] += bool(r["caught"])
        c["named"] += bool(r.get("named"))
    return out


def markdown(doc: dict[str, Any]) -> str:
    """The table of ``scene_sensitivity.md``."""
    lines = [
        f"# Planted errors in a scene's MuJoCo model: {Path(doc['scene']).name}",
        "",
        f"Each parameter changed alone by {doc['size']:g} (relative) in MuJoCo's compiled "
        f"model, the Rust side as read (`dualarm scene-sensitivity`; arms {doc['arms']}, every "
        "grasp, pad and object parameter). Caught at L2: a check of the free run fails. Caught: "
        "at L2, or else at L3 (the closed loop of "
        f"`{Path(doc['l3_scenario']).name}` cut to {L3_DURATION:g} s). Named: L2's first "
        "suspect is the change, or indistinguishable from it in the run (sensitivities parallel "
        f"to {SAME}). Visible: caught, or the same change on the Rust side moves the L2 run by "
        f"at least {INVISIBLE:g} of its budget (the rest cannot be seen at this size: a centre "
        "of mass on a vertical first joint's axis, a link turning about one axis only).",
        "",
        "| class | changes | visible | caught at L2 | caught | named first |",
        "|---|---|---|---|---|---|",
    ]
    keys = ("changes", "visible", "caught_l2", "caught", "named")
    tot = dict.fromkeys(keys, 0)
    for k, c in doc["classes"].items():
        lines.append(f"| {k} | " + " | ".join(str(c[x]) for x in keys) + " |")
        if k in CLAIMED:
            for x in keys:
                tot[x] += c[x]
    share = 100 * tot["named"] / max(tot["caught"], 1)
    lines += [
        "| **claimed classes** | "
        + " | ".join(str(tot[x]) for x in keys[:-1])
        + f" | {tot['named']} ({share:.0f} %) |",
        "",
        "Visible but not caught, or caught and not named first:",
        "",
    ]
    for r in doc["rows"]:
        if r["visible"] and not (r["caught"] and r.get("named")):
            lines.append(
                f"- {r['parameter']}: caught {r['caught']} (L2 worst {r['worst_l2']:.2f} x "
                f"budget, L3 {r.get('worst_l3', float('nan')):.2f} x), first suspect "
                f"{r.get('first')}"
            )
    lines.append("")
    return "\n".join(lines)


def cli(args: argparse.Namespace) -> int:
    """Run, write ``scene_sensitivity.json`` and ``.md``; exit 1 when a claimed visible change
    is not caught or fewer than 90 % of them are named first."""
    from dualarm.errors import ValidationError
    from dualarm.outputs.staging import check_replaceable, staged_dir
    from dualarm.spatial.scene_check import scene_path

    if not (0 < args.size < 1):
        raise ValidationError(f"--size = {args.size}: need 0 < size < 1")
    why = "arm indices from 0, comma-separated: 0, 1, 0,1 or 0,1,2"
    try:
        arms = tuple(sorted({int(a) for a in args.arms.split(",")}))
    except ValueError:
        raise ValidationError(f"--arms = {args.arms!r}: {why}") from None
    if not arms or min(arms) < 0:
        raise ValidationError(f"--arms = {args.arms!r}: {why}")
    out = Path(args.out)
    check_replaceable(out, "scene-sensitivity")
    t0 = time.perf_counter()

    def progress(r: dict[str, Any]) -> None:
        if not args.quiet:
            what = (
                f"caught {'L2' if r['caught_l2'] else 'L3' if r['caught'] else 'no'}"
                f", named {r.get('named')} (first {r.get('first')})"
            )
            print(f"{time.perf_counter() - t0:7.1f} s  {r['parameter']}: {what}",
                  file=sys.stderr, flush=True)  # fmt: skip

    doc = run(scene_path(args.scene), args.size, arms, progress, args.scenario)
    with staged_dir(out, "scene-sensitivity") as tmp:
        (tmp / "scene_sensitivity.json").write_text(json.dumps(doc, indent=1) + "\n")
        (tmp / "scene_sensitivity.md").write_text(markdown(doc))
    print(markdown(doc))
    claimed = [r for r in doc["rows"] if r["class"] in CLAIMED and r["visible"]]
    caught = all(r["caught"] for r in claimed)
    named = sum(bool(r.get("named")) for r in claimed) >= 0.9 * len(claimed)
    return 0 if caught and named else 1
