"""``dualarm scene-sweep SCENARIO``: random correct variants of a 3-D scenario and its scene,
each run through L2 (both plants free from a moving start), L3 and L4 (both plants in closed
loop; ``--levels`` picks) : the gate must pass every one (a fail or a warning
on a correct model is a false alarm).

A sample (:func:`sample`, reproducible from ``--seed`` and its index) changes, the same on the
Rust side and in MuJoCo's compiled model: every carried body's mass, centre of mass
coordinates and principal inertias by a factor in ``1 +- 0.1`` (both arms, independently);
per hand the grasp's stiffnesses (translational and rotational) by a factor in ``0.3..3``
(log-uniform); the object's mass and principal inertias by a factor in ``0.5..2``; the
trajectory (``lift`` each axis in ``+-0.1`` m, ``turn`` each axis in ``+-0.3`` rad); every
controller gain by a factor in ``1 +- 0.2``. The results (``sweep.json``: per sample its
changes, verdict, every check's value, budget and ratio to its floor) go to ``--out``.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import mujoco

    from dualarm.spatial.scene3d import Scene3
    from dualarm.spatial.scene_control import Sides

import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np


def _arm_changes(rng: np.random.Generator, params: dict[str, Any]) -> dict[tuple[Any, ...], float]:
    """Random inertial changes of one arm's parameters: ``{(key, b, k): new value}``."""
    out: dict[tuple[Any, ...], float] = {}
    for b, mass in enumerate(params["body_mass"]):
        if mass <= 0:
            continue
        out[("body_mass", b)] = mass * rng.uniform(0.9, 1.1)
        for k in range(3):
            out[("body_ipos", b, k)] = params["body_ipos"][b][k] * rng.uniform(0.9, 1.1)
            out[("body_inertia", b, k)] = params["body_inertia"][b][k] * rng.uniform(0.9, 1.1)
    return out


def _apply(params: dict[str, Any], changes: dict[tuple[Any, ...], float]) -> dict[str, Any]:
    import copy

    p = copy.deepcopy(params)
    for where, v in changes.items():
        if len(where) == 2:
            p[where[0]][where[1]] = v
        else:
            p[where[0]][where[1]][where[2]] = v
    return p


def sample(
    scene: Scene3, doc: dict[str, Any], seed: int, index: int
) -> tuple[Sides, str, dict[str, Any]]:
    """Sample ``index`` of the sweep: ``(Sides, scenario text, changes)`` (module doc)."""
    from dualarm.spatial.arms import build
    from dualarm.spatial.scene_control import Sides
    from dualarm.spatial.scene_suspects import _arm_parts

    rng = np.random.default_rng([seed, index])
    parts = _arm_parts(scene)
    arms, arm_changes = [], []
    for (params, kind, info), hand in zip(parts, scene.hands, strict=True):
        ch = _arm_changes(rng, params)
        arm_changes.append(ch)
        arms.append(build(_apply(params, ch), hand, kind, info))
    names = [p[0]["body_names"] for p in parts]

    def edit(
        m: mujoco.MjModel, arm_changes: list[Any] = arm_changes, names: list[Any] = names
    ) -> None:
        import mujoco

        for a, ch in enumerate(arm_changes):
            for where, v in ch.items():
                b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"a{a}/{names[a][where[1]]}")
                if where[0] == "body_mass":
                    m.body_mass[b] = v
                elif where[0] == "body_ipos":
                    m.body_ipos[b][where[2]] = v
                    m.body_sameframe[b] = 0
                else:
                    m.body_inertia[b][where[2]] = v

    comp = []
    for c in scene.compliance:
        f_lin, f_rot = np.exp(rng.uniform(math.log(0.3), math.log(3.0), 2))
        comp.append((c[0] * f_lin, c[1], c[2] * f_rot, c[3]))
    f_m = math.exp(rng.uniform(math.log(0.5), math.log(2.0)))
    while True:  # principal moments of a real body: each at most the sum of the others
        f_i = np.exp(rng.uniform(math.log(0.5), math.log(2.0), 3))
        moments = np.linalg.eigvalsh(scene.inertia * np.sqrt(np.outer(f_i, f_i)))
        if moments.sum() >= 2 * moments.max():
            break
    sc = dataclasses.replace(
        scene,
        compliance=tuple(comp),
        mass=scene.mass * f_m,
        inertia=scene.inertia * np.sqrt(np.outer(f_i, f_i)),
    )
    d = json.loads(json.dumps(doc))
    d["trajectory"]["lift"] = list(rng.uniform(-0.1, 0.1, 3))
    d["trajectory"]["turn"] = list(rng.uniform(-0.3, 0.3, 3))
    for k, v in d["controller"].items():
        if k != "type" and isinstance(v, (int, float)) and not isinstance(v, bool):
            d["controller"][k] = float(v) * rng.uniform(0.8, 1.2)
    changes = {
        "grasp stiffness factors": [
            [x[0] / c[0], (x[2] / c[2]) if c[2] else 1.0]
            for x, c in zip(comp, scene.compliance, strict=True)
        ],
        "object mass factor": f_m,
        "object inertia factors": list(f_i),
        "trajectory": d["trajectory"],
        "controller": d["controller"],
        "arm parameters changed": sum(len(c) for c in arm_changes),
    }
    sides = Sides(rust=sc, mujoco=sc, arms=tuple(arms), edit=edit)
    return sides, json.dumps(d), changes


def run_sample(task: tuple[Any, ...]) -> dict[str, Any]:
    """One sample's checks (``task``: scenario path, seed, index, levels, and your own
    controller's ``module:Class`` or None: run in a process of its own,
    :mod:`dualarm.isolation`)."""
    from dualarm.isolation import Isolated
    from dualarm.spatial import scene3d, scene_check, scene_control

    path, seed, index, levels, spec = task
    user = Isolated(spec) if spec else None
    text, scene_file = scene_control.load_scenario(path)
    scene = scene3d.load_scene(scene_file)
    sides, text_i, changes = sample(scene, json.loads(text), seed, index)
    t0 = time.perf_counter()
    label = f"sample {index}"
    try:
        checks = []
        if "L2" in levels:
            checks += scene_check.l2_checks(sides.mujoco, 0.05, rust_scene=sides.rust,
                                            edit=sides.edit, arms=sides.arms)  # fmt: skip
        if "L3" in levels:
            traces: dict[str, Any] = {}
            checks += scene_control.l3_checks(
                sides, text_i, str(path), label, traces=traces, user=user
            )
            checks += scene_control.l4_checks(sides, text_i, str(path), label, traces, user=user)
        failure = ""
    except Exception as e:  # a run that breaks is a failed sample, named
        checks, failure = [], f"{type(e).__name__}: {e}"
    rows = []
    for c in checks:
        fl = c.floor or {}
        floor = fl.get("step_rust", 0) + fl.get("step_mujoco", 0) + 4 / 3 * fl.get("weld", 0)
        rows.append(
            {
                "name": c.name,
                "severity": c.severity,
                "value": float(c.value),
                "budget": float(c.budget),
                "ratio": float(c.value) / floor if floor else None,
            }
        )
    bad = [r["name"] for r in rows if r["severity"] in ("fail", "warn")]
    return {
        "index": index,
        "changes": changes,
        "failure": failure,
        "checks": rows,
        "verdict": "fail" if failure or bad else "pass",
        "false_alarms": bad,
        "wall_s": time.perf_counter() - t0,
    }


def cli(args: argparse.Namespace) -> int:
    """Run the sweep; exit 1 when any sample fails or warns (a false alarm)."""
    from dualarm.outputs.staging import check_replaceable, staged_dir
    from dualarm.tools.sweep import check_samples
    from dualarm.workers import run_tasks, worker_count

    check_samples(args.samples)
    args.jobs = worker_count(args.jobs, "--jobs")
    # the retired scene-sweep verb has neither option
    threads = worker_count(getattr(args, "threads", 1), "--threads")
    scheduler = getattr(args, "scheduler", None)
    path = Path(args.scenario)
    from dualarm.spatial import scene3d, scene_control

    text, scene_file = scene_control.load_scenario(path)
    scene = scene3d.load_scene(scene_file)
    sides = scene_control.Sides.same(scene)
    scene_control.controller(sides, text, str(path))
    spec = getattr(args, "controller", None)
    if spec:  # imports and constructs, in a process of its own, before any work (else exit 2)
        from dualarm.isolation import load_optional

        load_optional(spec, scene_control.setup(sides, text, str(path)))
    out = Path(args.out)
    check_replaceable(out, "scene-sweep")
    results: list[Any] = []
    t0 = time.perf_counter()

    def done(r: dict[str, Any]) -> None:
        results.append(r)
        if not args.quiet:
            print(
                f"{time.perf_counter() - t0:7.1f} s  sample {r['index']}: {r['verdict']}"
                f"{' ' + ', '.join(r['false_alarms']) if r['false_alarms'] else ''}"
                f"{' ' + r['failure'] if r['failure'] else ''}",
                file=sys.stderr,
                flush=True,
            )

    levels = {"all": ("L2", "L3"), "l2": ("L2",), "l3": ("L3",)}[args.levels]
    tasks = [(str(path), args.seed, i, levels, spec) for i in range(args.samples)]
    interrupted = False
    try:
        run_tasks(run_sample, tasks, done, jobs=args.jobs, threads=threads, scheduler=scheduler,
                  say=lambda m: print(m, file=sys.stderr, flush=True))  # fmt: skip
    except KeyboardInterrupt:
        interrupted = True
    if interrupted and not results:  # an earlier sweep.json in --out stays as it was
        print(f"INTERRUPTED: 0/{args.samples} samples finished; nothing written, {out} left as "
              "it was; no verdict")  # fmt: skip
        return 130
    results.sort(key=lambda r: r["index"])
    ratios: dict[str, Any] = {}
    for r in results:
        for c in r["checks"]:
            if c["ratio"] is not None:
                ratios.setdefault(c["name"], []).append(c["ratio"])
    doc = {
        "schema": "dualarm.scene-sweep/1",
        "scenario": str(path),
        "seed": args.seed,
        "levels": list(levels),
        "controller": spec or "scenario",
        "jobs": args.jobs,
        "threads": threads,
        "scheduler": scheduler,
        "samples": len(results),
        "interrupted": interrupted,
        "false_alarms": sum(r["verdict"] != "pass" for r in results),
        "ratio_to_floor": {
            k: {"min": min(v), "median": float(np.median(v)), "max": max(v)}
            for k, v in sorted(ratios.items())
        },
        "wall_s": time.perf_counter() - t0,
        "results": results,
    }
    with staged_dir(out, "scene-sweep") as tmp:
        (tmp / "sweep.json").write_text(json.dumps(doc, indent=1) + "\n")
    print(
        f"{path.name}: {len(results)} samples, {doc['false_alarms']} false alarms; "
        f"ratio to the floor: "
        + ", ".join(f"{k} max {v['max']:.2f}" for k, v in doc["ratio_to_floor"].items())
    )
    if interrupted:
        print("INTERRUPTED")
        return 130
    return 1 if doc["false_alarms"] else 0
