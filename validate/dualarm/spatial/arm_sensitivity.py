"""``dualarm arm-sensitivity``: planted errors in real arms, on a ladder of sizes, and what
catches and names them.

For each arm (an MJCF or URDF file and its hand), each carried body with mass (its mass, the
three coordinates of its centre of mass, its three principal moments of inertia) and each
joint (its armature), one number is changed by a relative size (of ``max(|value|, floor)``,
the floors of the suspects: 0.1 m for positions, 1e-4 kg m^2 for inertias, 0.01 for
armature) in the compiled model, on two sides:

- ``reading``: the Rust arm is read from the changed model and ``check-arm`` compares it with
  MuJoCo on the file as it is (1000 states, budget ``arm_check.BUDGET``): a fault in how the
  core reads or computes an arm. When ``M`` or ``h`` fail, check-arm's suspects name the
  parameter its reading got wrong;
- ``file``: ``compare-arms`` compares the file (A) with its changed copy (B) (40 states,
  ``--rtol`` 1e-12): two descriptions of one arm that differ.

Per change: the smallest size that fails (the sizes above it are not run again, but for
0.1 %), and whether the first suspect names the change at that size and at 0.1 % (alone, or
tied with the parameters the joint-space dynamics cannot tell apart from it:
``compare_arms.TIE``). A change the dynamics cannot see at all (the first link's mass when
its centre of mass sits on the first joint's vertical axis) changes neither ``M`` nor ``h``
on any state: it is counted as invisible, not as a miss.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from os import PathLike
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import mujoco

    from dualarm.spatial.arms import Arm3

import copy
import time
from pathlib import Path

import numpy as np

from dualarm.spatial import arm_check
from dualarm.spatial.arms import random_states
from dualarm.spatial.compare_arms import STATES, Suspects, _signature

SIZES = tuple(10.0**-k for k in range(12, 1, -1))  # 1e-12 .. 1e-2
SIDES = ("reading", "file")
CLASSES = ("mass", "com", "inertia", "armature")
#: The size the issue's claim is made at: every visible change caught and named first.
CLAIM = 1e-3
FILE_RTOL = 1e-12


def plants(
    m: mujoco.MjModel, arm: Arm3, params: dict[str, Any]
) -> Iterator[tuple[str, str, Callable[[mujoco.MjModel, float], None]]]:
    """Every planted change of the arm: ``(class, label, apply)`` with ``apply(model, size)``
    changing the compiled model in place; ``label`` is the suspects' name of the parameter."""
    import mujoco

    obj = mujoco.mjtObj
    for name, mass in zip(params["body_names"], params["body_mass"], strict=True):
        if mass <= 0:
            continue
        b = mujoco.mj_name2id(m, obj.mjOBJ_BODY, name)

        def mass_(mm: mujoco.MjModel, s: float, b: int = b) -> None:
            mm.body_mass[b] *= 1 + s

        yield "mass", f"{name} mass", mass_
        for k, axis in enumerate("xyz"):

            def com(mm: mujoco.MjModel, s: float, b: int = b, k: int = k) -> None:
                mm.body_ipos[b, k] += s * max(abs(mm.body_ipos[b, k]), 0.1)

            yield "com", f"{name} com {axis}", com
        for k in range(3):

            def inertia(mm: mujoco.MjModel, s: float, b: int = b, k: int = k) -> None:
                mm.body_inertia[b, k] += s * max(mm.body_inertia[b, k], 1e-4)

            yield "inertia", f"{name} inertia {k + 1}", inertia
    for name, dof in zip(arm.joint_names, arm.info["dof"], strict=True):

        def armature(mm: mujoco.MjModel, s: float, dof: int = dof) -> None:
            mm.dof_armature[dof] += s * max(mm.dof_armature[dof], 0.01)

        yield "armature", f"{name} armature", armature


def run_arm(
    path: str | PathLike[str],
    hand: str,
    sizes: tuple[float, ...] = SIZES,
    sides: tuple[str, ...] = SIDES,
    progress: Callable[[str], object] | None = None,
    rows: list[dict[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """The planted changes of one arm on both sides: one row per change and side, appended to
    ``rows`` (a new list if none) as each change is finished, so an interruption keeps them."""
    from dualarm.spatial.arms import arm_params, build, compile_model

    path = Path(path)
    m = compile_model(path)
    params, kind, info = arm_params(m, hand, str(path))
    arm = build(params, hand, kind, info)
    states = list(random_states(arm, STATES, 0))
    sig_a = _signature(arm, states)
    file_suspects = Suspects(params, hand, kind, info, states) if "file" in sides else None
    rows = [] if rows is None else rows
    for cls, label, apply in plants(m, arm, params):
        cases = {side: _row(path, hand, cls, label, side) for side in sides}
        for size in sorted(sizes):
            wrong = copy.copy(m)
            apply(wrong, size)
            pw, kw, iw = arm_params(wrong, hand, str(path))
            wrong_arm = build(pw, hand, kw, iw)
            sig_w = _signature(wrong_arm, states)
            if np.array_equal(sig_w, sig_a):  # the joint-space dynamics do not see it
                for row in cases.values():
                    row["visible"] = False
                break
            for side, row in cases.items():
                first = row["caught_at"] is None
                if not first and size != CLAIM:
                    continue  # caught at a smaller size: only the claim's size is looked at
                if side == "file":
                    assert file_suspects is not None  # "file" in sides
                    res = file_suspects.explain(sig_w)
                    caught = max(res["worst"].values()) > FILE_RTOL
                    named = caught and label in res["tied"]
                else:
                    worst = arm_check.worst_differences(m, wrong_arm, 1000, 0)
                    caught = max(worst.values()) > arm_check.BUDGET
                    named = caught and label in arm_check.suspects(m, wrong_arm, pw)["tied"]
                if caught and first:
                    row["caught_at"] = size
                    row["named_at_caught"] = named
                if size == CLAIM:
                    row["named_at_claim"] = named
        rows += cases.values()
        if progress:
            progress(f"[arm-sensitivity] {path.name}:{hand}: {label}")
    return rows


def _row(path: str | PathLike[str], hand: str, cls: str, label: str, side: str) -> dict[str, Any]:
    return {
        "arm": str(path),
        "hand": hand,
        "class": cls,
        "parameter": label,
        "side": side,
        "visible": True,
        "caught_at": None,
        "named_at_caught": None,
        "named_at_claim": None,
    }


def table(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per arm, class and side: how many changes the dynamics see, the smallest size that
    catches all of them and the smallest that catches any, and the share named first at the
    smallest size caught and at :data:`CLAIM`."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["arm"], r["hand"], r["class"], r["side"]), []).append(r)
    out = []
    for (arm, hand, cls, side), rs in groups.items():
        vis = [r for r in rs if r["visible"]]
        caught = [r["caught_at"] for r in vis]
        every = None if not vis or None in caught else max(caught)
        some = min((c for c in caught if c is not None), default=None)
        out.append(
            {
                "arm": arm,
                "hand": hand,
                "class": cls,
                "side": side,
                "changes": len(rs),
                "visible": len(vis),
                "all_caught_at": every,
                "first_caught_at": some,
                "named_at_caught": _share([r["named_at_caught"] for r in vis]),
                "named_at_claim": _share([r["named_at_claim"] for r in vis]),
            }
        )
    return out


def _share(flags: Iterable[object]) -> float | None:
    got = [bool(f) for f in flags]
    return sum(got) / len(got) if got else None


def verdict(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The claim at :data:`CLAIM` (0.1 %): every visible change caught, and named first in at
    least 90 % of them, on each side."""
    out = {}
    for side in {r["side"] for r in rows}:
        vis = [r for r in rows if r["side"] == side and r["visible"]]
        missed = [r["parameter"] for r in vis if r["caught_at"] is None or r["caught_at"] > CLAIM]
        named = _share([r["named_at_claim"] for r in vis]) or 0.0
        out[side] = {
            "visible": len(vis),
            "missed_at_claim": missed,
            "named_first_at_claim": named,
            "met": not missed and named >= 0.9,
        }
    return out


def _pct(x: float | None) -> str:
    return "not caught" if x is None else f"{x * 100:g} %"


def markdown(doc: dict[str, Any]) -> str:
    """The committed table (``arm_sensitivity.md``)."""
    lines = [
        f"# dualarm arm-sensitivity ({doc['created']}, {doc['wall_s']:.0f} s)",
        "",
        *(
            ["**Interrupted**: the changes finished before the signal only; no verdict.", ""]
            if doc.get("interrupted")
            else []
        ),
        "Planted relative changes of one number of a real arm (of `max(|value|, floor)`), read "
        "by the Rust core (`reading`: check-arm against MuJoCo on the file as it is, 1000 "
        "states, budget 1e-12) or written into a copy of the file (`file`: compare-arms, 40 "
        f"states, rtol 1e-12); sizes {', '.join(_pct(s) for s in doc['sizes'])}. `visible`: "
        "changes that alter `M` or `h` at all; `all caught at`: the smallest size catching "
        "every visible change of the class; `named first`: the share whose first suspect (or "
        "its tie) is the change, at the smallest size caught and at 0.1 %.",
        "",
        "| arm | class | side | changes | visible | all caught at | first caught at "
        "| named first (at caught) | named first at 0.1 % |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for t in doc["table"]:
        nc = "-" if t["named_at_caught"] is None else f"{t['named_at_caught'] * 100:.0f} %"
        n1 = "-" if t["named_at_claim"] is None else f"{t['named_at_claim'] * 100:.0f} %"
        lines.append(
            f"| {Path(t['arm']).parent.name}/{Path(t['arm']).name} ({t['hand']}) | {t['class']} "
            f"| {t['side']} "
            f"| {t['changes']} | {t['visible']} | {_pct(t['all_caught_at'])} "
            f"| {_pct(t['first_caught_at'])} | {nc} | {n1} |"
        )
    lines += ["", "At 0.1 %:", ""]
    for side, v in sorted(doc["verdict"].items()):
        flag = "met" if v["met"] else "MISSED"
        lines.append(
            f"- {side}: {v['visible']} visible changes, {len(v['missed_at_claim'])} not caught, "
            f"{v['named_first_at_claim'] * 100:.1f} % named first: {flag}"
        )
    return "\n".join(lines) + "\n"


def run(
    arms: list[tuple[str, str]],
    sizes: tuple[float, ...] = SIZES,
    sides: tuple[str, ...] = SIDES,
    progress: Callable[[str], object] | None = None,
) -> dict[str, Any]:
    """The whole study over ``arms`` (``(file, hand)`` pairs): the document
    (``dualarm.arm-sensitivity/1``)."""
    import datetime

    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    interrupted = False
    try:
        for path, hand in arms:
            run_arm(path, hand, sizes, sides, progress, rows)
    except KeyboardInterrupt:  # Ctrl-C, SIGTERM: the finished changes are kept
        interrupted = True
    return {
        "schema": "dualarm.arm-sensitivity/1",
        "interrupted": interrupted,
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "wall_s": time.perf_counter() - t0,
        "sizes": sorted(sizes),
        "sides": list(sides),
        "arms": [{"file": str(p), "hand": h} for p, h in arms],
        "table": table(rows),
        "verdict": verdict(rows),
        "rows": rows,
    }


def write(doc: dict[str, Any], out: Path) -> Path:
    """``arm_sensitivity.json`` and ``arm_sensitivity.md`` into ``out`` (staged: nothing
    half-written)."""
    import json

    from dualarm.outputs.staging import staged_dir

    with staged_dir(out, "arm-sensitivity") as tmp:
        (tmp / "arm_sensitivity.json").write_text(json.dumps(doc, indent=1) + "\n")
        (tmp / "arm_sensitivity.md").write_text(markdown(doc))
    return out
