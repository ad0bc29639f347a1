"""``dualarm scene-sensitivity SCENE``: planted errors in a scene's MuJoCo model, one at a time,
and whether L2 catches and names them.

For each parameter of :func:`dualarm.scene_suspects.parameters` (the arms' given by ``--arms``,
every grasp, pad and object parameter), MuJoCo's side is changed by ``--size`` (0.1 % by
default: a mass, inertia, stiffness or damping times ``1 + size``; a centre of mass coordinate
or offset moved by ``size`` of its scale) while the Rust side keeps the file's value; L2 runs
(:mod:`dualarm.scene_check`) and the suspects (:class:`dualarm.scene_suspects.SceneSuspects`)
rank every parameter. Per change:

- **visible**: the same change made on the Rust side moves the L2 run by at least twice its
  budget (a check fails beyond twice its budget, warns between; the budget is ``K`` times the
  measured floor): a change below that cannot fail any check at this size and is counted
  apart, never as a miss (a centre of mass on a vertical first joint's axis, the inertias of a
  link that turns about one axis only);
- **caught**: an L2 check fails (``warned``: the worst only warns);
- **named**: the first suspect is the change, or tied with it (its sensitivity indistinguishable
  from the change's in this run: cosine above :data:`SAME`).

``scene_sensitivity.json`` holds every row; ``scene_sensitivity.md`` the table per class.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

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


def run(scene_file, size: float = 1e-3, arms=(0,), progress=None) -> dict:
    """Every planted change of the module doc: the document of ``scene_sensitivity.json``."""
    from dualarm import scene3d, scene_check
    from dualarm.scene_suspects import SceneSuspects, delta, parameters, plant, vector

    t0 = time.perf_counter()
    scene = scene3d.load_scene(scene_file)
    runs: dict = {}
    duration = 0.05
    nominal = scene_check.l2_checks(scene, duration, runs=runs)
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
        effect = float(
            np.abs(
                vector(
                    sus.nominal,
                    scene_check.rust_run(sc_r, scene_check.DT, duration, arms_r, motion=sus.motion),
                    budgets,
                )
            ).max()
        )
        row = {
            "parameter": label,
            "class": klass(label),
            "value": prm.value,
            "unit": prm.unit,
            "effect": effect,
            "visible": effect >= 2.0,
        }
        if row["visible"]:
            sc, edit = plant(scene, label, size)
            checks = scene_check.l2_checks(sc, duration, rust_scene=scene, edit=edit)
            row["caught"] = any(c.severity == "fail" for c in checks)
            row["warned"] = not row["caught"] and any(c.severity == "warn" for c in checks)
            row["worst"] = max((c.value / c.budget for c in checks if c.budget), default=0.0)
            m = scene_check.mujoco_run(
                sc, scene_check.DT, duration, scene3d.WELD_SOLREF, edit, sus.motion
            )
            top = sus.explain(m, top=3)
            first = top[0]["parameter"] if top else ""
            f = sus.cols.get(first)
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
        "schema": "dualarm.scene-sensitivity/1",
        "scene": str(scene_file),
        "size": size,
        "arms": list(arms),
        "budgets": budgets,
        "wall_s": time.perf_counter() - t0,
        "classes": table(rows),
        "rows": rows,
    }


def table(rows: list[dict]) -> dict:
    """Per class: changes, visible, caught, named first (alone or tied) among the visible."""
    out = {}
    for r in rows:
        c = out.setdefault(r["class"], {"changes": 0, "visible": 0, "caught": 0, "named": 0})
        c["changes"] += 1
        if r["visible"]:
            c["visible"] += 1
            c["caught"] += bool(r.get("caught"))
            c["named"] += bool(r.get("named"))
    return out


def markdown(doc: dict) -> str:
    """The table of ``scene_sensitivity.md``."""
    lines = [
        f"# Planted errors in a scene's MuJoCo model: {Path(doc['scene']).name}",
        "",
        f"Each parameter changed alone by {doc['size']:g} (relative) in MuJoCo's compiled "
        f"model, the Rust side as read (`dualarm scene-sensitivity`; arms {doc['arms']}, every "
        "grasp, pad and object parameter). Visible: the same change on the Rust side moves the "
        "L2 run by at least twice its budget (where a check fails). Caught: an L2 check fails. "
        "Named: the first suspect is "
        "the change, or indistinguishable from it in the run (sensitivities parallel to "
        f"{SAME}).",
        "",
        "| class | changes | visible | caught | named first |",
        "|---|---|---|---|---|",
    ]
    tot = {"changes": 0, "visible": 0, "caught": 0, "named": 0}
    for k, c in doc["classes"].items():
        lines.append(f"| {k} | {c['changes']} | {c['visible']} | {c['caught']} | {c['named']} |")
        if k in CLAIMED:
            for x in tot:
                tot[x] += c[x]
    lines += [
        f"| **claimed classes** | {tot['changes']} | {tot['visible']} | {tot['caught']} | "
        f"{tot['named']} ({100 * tot['named'] / max(tot['visible'], 1):.0f} %) |",
        "",
        "Visible but not caught, or not named:",
        "",
    ]
    for r in doc["rows"]:
        if r["visible"] and not (r.get("caught") and r.get("named")):
            lines.append(
                f"- {r['parameter']}: caught {r.get('caught')}, worst "
                f"{r.get('worst', 0):.2f} x budget, first suspect {r.get('first')}"
            )
    lines.append("")
    return "\n".join(lines)


def cli(args) -> int:
    """Run, write ``scene_sensitivity.json`` and ``.md``; exit 1 when a claimed visible change
    is not caught or fewer than 90 % of them are named first."""
    from dualarm.errors import ValidationError
    from dualarm.scene_check import scene_path
    from dualarm.staging import check_replaceable, staged_dir

    if not (0 < args.size < 1):
        raise ValidationError(f"--size = {args.size}: need 0 < size < 1")
    try:
        arms = tuple(sorted({int(a) for a in args.arms.split(",")}))
    except ValueError:
        raise ValidationError(f"--arms = {args.arms!r}: 0, 1 or 0,1") from None
    if not set(arms) <= {0, 1}:
        raise ValidationError(f"--arms = {args.arms!r}: 0, 1 or 0,1")
    out = Path(args.out)
    check_replaceable(out, "scene-sensitivity")
    t0 = time.perf_counter()

    def progress(r):
        if not args.quiet:
            what = (
                f"caught {r['caught']} named {r['named']} (first {r['first']})"
                if r["visible"]
                else f"below the budget ({r['effect']:.2f} x)"
            )
            print(
                f"{time.perf_counter() - t0:7.1f} s  {r['parameter']}: {what}",
                file=sys.stderr,
                flush=True,
            )

    doc = run(scene_path(args.scene), args.size, arms, progress)
    with staged_dir(out, "scene-sensitivity") as tmp:
        (tmp / "scene_sensitivity.json").write_text(json.dumps(doc, indent=1) + "\n")
        (tmp / "scene_sensitivity.md").write_text(markdown(doc))
    print(markdown(doc))
    claimed = [r for r in doc["rows"] if r["class"] in CLAIMED and r["visible"]]
    caught = all(r["caught"] for r in claimed)
    named = sum(r["named"] for r in claimed) >= 0.9 * len(claimed)
    return 0 if caught and named else 1
