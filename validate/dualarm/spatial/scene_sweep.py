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
changes, verdict and every check; per check its ratio to the floor over the samples) go to
``--out`` as the one sweep document (``dualarm.sweep/2``, with ``report.html`` and
``histograms.png``), as a planar sweep's.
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
    from dualarm.spatial.scene3d import prefixes
    from dualarm.spatial.scene_control import Sides
    from dualarm.spatial.scene_suspects import _arm_parts, owners

    rng = np.random.default_rng([seed, index])
    parts = _arm_parts(scene)
    arm_changes = [_arm_changes(rng, params) for params, _, _ in parts]
    names = [p[0]["body_names"] for p in parts]
    # a body of a robot of several arms is one MuJoCo body: every arm's copy takes its
    # owner's draw (scene_suspects.owners), so both sides hold one value
    own = owners(scene, parts)
    for a, ch in enumerate(arm_changes):
        for where in ch:
            o = own[a][names[a][where[1]]]
            if o != a:
                ch[where] = arm_changes[o][
                    (where[0], names[o].index(names[a][where[1]]), *where[2:])
                ]
    arms = [
        build(_apply(params, ch), hand, kind, info)
        for (params, kind, info), hand, ch in zip(parts, scene.hands, arm_changes, strict=True)
    ]
    pre = prefixes(scene)

    def edit(
        m: mujoco.MjModel,
        arm_changes: list[Any] = arm_changes,
        names: list[Any] = names,
        pre: list[str] = pre,
    ) -> None:
        import mujoco

        for a, ch in enumerate(arm_changes):
            for where, v in ch.items():
                b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"{pre[a]}{names[a][where[1]]}")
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
    if "waypoints" in d["trajectory"]:  # each waypoint moved by what the shorthand draws
        for w in d["trajectory"]["waypoints"]:
            w["lift"] = [x + y for x, y in zip(w["lift"], rng.uniform(-0.1, 0.1, 3), strict=True)]
            w["turn"] = [x + y for x, y in zip(w["turn"], rng.uniform(-0.3, 0.3, 3), strict=True)]
    else:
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
    :mod:`dualarm.isolation`), as a sample of ``dualarm.sweep/2``
    (:data:`dualarm.outputs.output_schemas.SAMPLE`): its changes as ``params``, no
    ``scenario`` file (the changes to the scene's arms, grasp and object live in MuJoCo's
    compiled model and the Rust side, not in a file)."""
    from dualarm.isolation import factory
    from dualarm.spatial import scene3d, scene_check, scene_control

    path, seed, index, levels, (spec, in_process) = task
    user = factory(spec, in_process)
    text, scene_file = scene_control.load_scenario(path)
    scene = scene3d.load_scene(scene_file)
    sides, text_i, changes = sample(scene, json.loads(text), seed, index)
    t0 = time.perf_counter()
    label = f"sample {index}"
    checks: list[Any] = []
    failure = None
    try:
        if "L2" in levels:
            checks += scene_check.l2_checks(sides.mujoco, 0.05, rust_scene=sides.rust,
                                            edit=sides.edit, arms=sides.arms)  # fmt: skip
        if "L3" in levels:
            traces: dict[str, Any] = {}
            checks += scene_control.l3_checks(
                sides, text_i, str(path), label, traces=traces, user=user
            )
            checks += scene_control.l4_checks(sides, text_i, str(path), label, traces, user=user)
            stops = [tr["failure"] for tr in traces.values() if tr.get("failure")]
            failure = stops[0] if stops else None
    except Exception as e:  # a run that breaks is a failed sample, named
        checks, failure = [], f"{type(e).__name__}: {e}"
    return {
        "index": index,
        "name": f"{Path(path).stem}_sample{index:04d}",
        "params": changes,
        "scenario": None,
        "checks": [c.to_json() for c in checks],
        "l3": {c.name: c.value for c in checks if c.level == "L3"},
        "failure": failure,
        "wall_s": time.perf_counter() - t0,
    }


def ratio_to_floor(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per L2/L3 check over the samples, its value over its measured floor (``step_rust +
    step_mujoco + 4/3 weld``, :func:`dualarm.gate.floor.weld_floor`): min, median and max
    (how close the budgets sit to the floor)."""
    from dualarm.gate.floor import weld_floor

    ratios: dict[str, list[float]] = {}
    for r in results:
        for c in r["checks"]:
            fl = c.get("floor") or {}
            floor = weld_floor(fl.get("step_rust", 0), fl.get("step_mujoco", 0), fl.get("weld", 0))
            if floor and isinstance(c["value"], float):
                ratios.setdefault(c["name"], []).append(c["value"] / floor)
    return {
        k: {"min": min(v), "median": float(np.median(v)), "max": max(v)}
        for k, v in sorted(ratios.items())
    }


def cli(args: argparse.Namespace) -> int:
    """Run the sweep into the one sweep document (``dualarm.sweep/2``: sweep.json, report.html,
    histograms.png; :mod:`dualarm.tools.sweep`); exit 1 when any sample fails or warns (a
    false alarm on a correct model), 130 when interrupted."""
    from dualarm.outputs.staging import check_replaceable
    from dualarm.tools import sweep
    from dualarm.workers import worker_count

    sweep.check_samples(args.samples)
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

        setup = scene_control.setup(sides, text, str(path))
        load_optional(spec, setup, getattr(args, "in_process", False))
    out = Path(args.out)
    check_replaceable(out, "sweep")
    sweep.pyplot()  # imported now, not on an interrupted sweep's way out
    progress = sweep.Progress(args.samples, enabled=not args.quiet)
    levels = {"all": ("L2", "L3"), "l2": ("L2",), "l3": ("L3",)}[args.levels]
    only = getattr(args, "sample", None)  # the retired scene-sweep verb has no --sample
    mode = (spec, getattr(args, "in_process", False))
    tasks = [(str(path), args.seed, i, levels, mode) for i in sweep.indices(args.samples, only)]
    t0 = time.perf_counter()
    ordered, interrupted = sweep.run_samples(run_sample, tasks, progress, args.jobs, threads,
                                             scheduler)  # fmt: skip
    doc = sweep.aggregate(ordered, path, args.samples, args.seed, args.jobs, scheduler,
                          interrupted, time.perf_counter() - t0, strict=True,
                          only=only)  # fmt: skip
    doc.update(controller=spec or "scenario", threads=threads, levels=list(levels),
               ratio_to_floor=ratio_to_floor(ordered))  # fmt: skip
    return sweep.finish(doc, out)
