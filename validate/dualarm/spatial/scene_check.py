"""``dualarm check-scene SCENE``: the closed chain of two real arms and one object in 3-D,
the Rust reference plant against MuJoCo (:mod:`dualarm.spatial.scene3d`), at two levels.

- **L1**: each arm as ``check-arm`` checks it, at its base pose (``J``, ``J_dot q_dot``, ``M``,
  ``h``, passive forces on ``--states`` random states, budget ``arm_check.BUDGET``); the grasp
  springs (:func:`dualarm.spatial.scene3d.spring_check`: the pad wrenches against MuJoCo's pad-joint
  passive forces, and the pads' relative velocity, on random states; budgets
  :data:`SPRING_BUDGET`, :data:`VELOCITY_BUDGET`, round-off scale: measured 5e-13 and 2e-14).
- **L2**: both plants free under gravity with zero torque for ``--duration`` s from the
  scene's initial pose moving (the object at :data:`TWIST0`, each arm carrying its hand with
  it; RK4, the Rust plant at :data:`DT`, MuJoCo at :func:`mujoco_dt` with the welds at
  :func:`weld`): the largest difference of the joint
  angles, the object's position and its attitude. Each signal's budget is ``WELD_K x floor``
  (:func:`dualarm.gate.floor.weld_checks`), the
  floor measured by reruns as for the planar plants (:mod:`dualarm.gate.floor`): the Rust plant at
  half the step, MuJoCo at half the step, and MuJoCo with the welds' time constant halved (the
  soft weld's error of the nominal run is ``4/3`` of that change, Richardson; the halved weld
  runs at half the step, since MuJoCo keeps a time constant of at least two steps). The
  difference is the floor: 1.00 x on the shipped scenes and at most 1.55 x (point grasps) and
  1.14 x (rigid) over random correct variants (``dualarm sweep --levels l2``;
  ``reports/scene_sweep/``), so ``WELD_K`` =
  :data:`dualarm.gate.floor.WELD_K`; planted 0.1 % errors in MuJoCo's model and what catches them:
  ``dualarm scene-sensitivity`` (``reports/scene_sensitivity/``).

The report (``--out``: ``scene_check.json``, ``--junit``) and the exit codes are
``check-arm``'s.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dualarm.gate.checks import Check
from dualarm.gate.floor import weld_checks

if TYPE_CHECKING:
    import mujoco

    from dualarm.spatial.arms import Arm3
    from dualarm.spatial.scene3d import Scene3

#: L1 budgets of the grasp springs (relative to each quantity's scale, or 1).
SPRING_BUDGET = 1e-11
VELOCITY_BUDGET = 1e-12
#: L2's step (s) of the Rust plant (and of MuJoCo with a point grasp), and the welds' damping
#: ratio.
DT = 2.5e-5
WELD_DAMPING = 1.0
#: MuJoCo's L2 step per grasp, as a divisor of :data:`DT`; its welds' time constant is two of
#: those steps (MuJoCo's least). The weld's softness is a rigid grasp's whole L2 floor (the
#: steps' part is 1e-4 of it) and falls with the square of the time constant, measured on the
#: four shipped rigid scenes to a quarter step (the difference 16.0 x smaller at DT / 4, 64 x at
#: DT / 8): at DT / 4 the floor is 16 x lower and L2 sees 16 x smaller model errors (on Baxter,
#: 0.1 % of a shoulder link's mass or a first joint's damping). A point grasp's difference
#: stops falling at about 1e-12 already at DT / 2 (rad, m; round-off, which no rerun
#: measures: 2 to 8 x the floor at DT / 4), so its MuJoCo runs stay at DT.
MUJOCO_DIVISOR = {"rigid": 4, "point": 1}


def mujoco_dt(scene: Scene3) -> float:
    """MuJoCo's L2 step for ``scene`` (s): :data:`DT` over :data:`MUJOCO_DIVISOR` of its grasp."""
    return DT / MUJOCO_DIVISOR[str(scene.grasp)]


def weld(scene: Scene3) -> tuple[float, float]:
    """The welds' ``solref`` of L2's nominal MuJoCo run of ``scene``: two of its steps, damped
    at :data:`WELD_DAMPING`."""
    return (2 * mujoco_dt(scene), WELD_DAMPING)


#: The object's twist at the start of L2 (m/s, rad/s, world; the arms carrying their hands
#: with it): a moving start excites every joint's inertia, armature and damping, which a fall
#: from rest leaves nearly still (the first joint's vertical axis).
TWIST0 = (0.05, -0.05, 0.05, 0.3, -0.3, 0.3)


def _samples(duration: float, dt: float) -> tuple[int, int]:
    """Steps per 5 ms sample and samples of a run."""
    per = max(1, int(round(0.005 / dt)))
    return per, max(1, int(round(duration / dt)) // per)


def initial_motion(scene: Scene3, arms: Sequence[Arm3] | None = None) -> tuple[Any, ...]:
    """The L2 runs' initial rates: the object at :data:`TWIST0`, each arm's joint rates
    carrying its hand with it (least norm, :meth:`dualarm._core.SpatialPlant.rates_with_object`
    on the Rust plant of ``scene``), so that the grasp springs start at rest."""
    from dualarm.spatial import scene3d

    qd = scene3d.rust_plant(scene, arms=arms).rates_with_object(list(TWIST0))
    return [np.asarray(x) for x in qd], np.asarray(TWIST0, float)


def rust_run(
    scene: Scene3,
    dt: float,
    duration: float,
    arms: Sequence[Arm3] | None = None,
    motion: tuple[Any, ...] | None = None,
) -> list[Any]:
    """The Rust plant of ``scene`` free from its initial pose moving as ``motion`` (default
    :func:`initial_motion`; ``arms``: its arms when already read, or changed ones): sampled
    every 5 ms, the joints (rad), the object's position (m) and attitude quaternion."""
    from dualarm.spatial import scene3d

    qd, twist = motion or initial_motion(scene, arms)
    p = scene3d.rust_plant(scene, qd=qd, twist=twist, arms=arms)
    zero = [[0.0] * len(q) for q in scene.q]
    per, count = _samples(duration, dt)
    out = []
    for _ in range(count):
        p.step(zero, dt, per)
        st = p.state()
        out.append((np.concatenate(st["q"]), st["pos"].copy(), st["quat"].copy()))
    return out


def mujoco_run(
    scene: Scene3,
    dt: float,
    duration: float,
    solref: Sequence[float],
    edit: Callable[[mujoco.MjModel], object] | None = None,
    motion: tuple[Any, ...] | None = None,
) -> list[Any]:
    """MuJoCo's model of ``scene`` free from its initial pose moving as ``motion`` (default
    :func:`initial_motion`; ``edit``: a planted change,
    :func:`dualarm.spatial.scene3d.mujoco_model`),
    sampled as :func:`rust_run`."""
    import mujoco

    from dualarm.spatial import scene3d
    from dualarm.spatial.arms import quat_matrix

    qd, twist = motion or initial_motion(scene)
    m, d, names = scene3d.mujoco_model(scene, dt, solref, edit)
    for i, dof in enumerate(names["dof"]):
        d.qvel[dof] = qd[i]
    fd = names["free_dof"]
    d.qvel[fd : fd + 3] = twist[:3]
    d.qvel[fd + 3 : fd + 6] = quat_matrix(scene.quat).T @ twist[3:]  # body frame
    mujoco.mj_forward(m, d)
    per, count = _samples(duration, dt)
    fq = names["free"]
    out = []
    for _ in range(count):
        mujoco.mj_step(m, d, nstep=per)
        qm = np.concatenate([d.qpos[a] for a in names["qpos"]])
        out.append((qm, d.qpos[fq : fq + 3].copy(), d.qpos[fq + 3 : fq + 7].copy()))
    return out


def _angle(qa: np.ndarray, qb: np.ndarray) -> float:
    """The rotation angle between two attitude quaternions, rad (from the relative
    quaternion's vector part: exact also for tiny angles, where an arccos of the dot product
    resolves only ~1e-8 rad)."""
    w = qa[0] * qb[0] + np.dot(qa[1:], qb[1:])
    v = qa[0] * qb[1:] - qb[0] * qa[1:] - np.cross(qa[1:], qb[1:])
    return 2.0 * float(np.arctan2(np.linalg.norm(v), abs(w)))


def _diffs(a: list[Any], b: list[Any]) -> dict[str, Any]:
    """Per signal the largest difference over the samples of two runs."""
    return {
        "joints": max(float(np.abs(x[0] - y[0]).max()) for x, y in zip(a, b, strict=True)),
        "object position": max(float(np.abs(x[1] - y[1]).max()) for x, y in zip(a, b, strict=True)),
        "object angle": max(_angle(x[2], y[2]) for x, y in zip(a, b, strict=True)),
    }


UNITS = {"joints": "rad", "object position": "m", "object angle": "rad"}


def l2_checks(
    scene: Scene3,
    duration: float,
    rust_scene: Scene3 | None = None,
    edit: Callable[[mujoco.MjModel], object] | None = None,
    runs: dict[str, Any] | None = None,
    arms: Sequence[Arm3] | None = None,
) -> list[Check]:
    """The L2 checks of the module doc (``rust_scene``: the Rust plant's scene, when it differs
    from MuJoCo's, or ``edit`` MuJoCo's compiled model: a planted error; ``runs``: a dict the
    nominal runs are stored into, ``rust`` and ``mujoco``; ``arms``: the Rust side's arms, when
    they differ from the files')."""
    rust_scene = rust_scene or scene
    mo = initial_motion(rust_scene, arms)  # both plants start alike: the Rust model's rates
    rust = rust_run(rust_scene, DT, duration, arms, motion=mo)
    rust_half = rust_run(rust_scene, DT / 2, duration, arms, motion=mo)
    dt, solref = mujoco_dt(scene), weld(scene)
    muj = mujoco_run(scene, dt, duration, solref, edit, mo)
    muj_half = mujoco_run(scene, dt / 2, duration, solref, edit, mo)
    # the weld halved at half the step (MuJoCo keeps a time constant >= 2 steps)
    muj_weld = mujoco_run(scene, dt / 2, duration, (solref[0] / 2, solref[1]), edit, mo)
    if runs is not None:
        runs.update(rust=rust, mujoco=muj)
    diffs = {
        "diff": _diffs(rust, muj),
        "step_rust": _diffs(rust, rust_half),
        "step_mujoco": _diffs(muj, muj_half),
        "weld": _diffs(muj_half, muj_weld),
    }
    return weld_checks("L2", "L2 free chain", f"{duration} s free under gravity", diffs, UNITS)


def run(
    path: str | PathLike[str], states: int = 1000, duration: float = 0.05, seed: int = 0
) -> tuple[list[Any], Scene3]:
    """Every check of the scene file ``path``, and the scene."""
    from dualarm.paths import display_path
    from dualarm.spatial import arm_check, scene3d

    sc = scene3d.load_scene(path)
    label = display_path(path)  # no machine folder in a report
    checks = []
    for i, (f, hand) in enumerate(zip(sc.files, sc.hands, strict=True)):
        arm_checks, _, _ = arm_check.run(f, hand, states, seed, sc.base_pos[i], sc.base_quat[i])
        for c in arm_checks:
            c.name = c.name.replace("L1 arm", f"L1 arm {i}")
            c.scenario = label
            checks.append(c)
    springs = scene3d.spring_check(sc, min(states, 200), seed)
    checks.append(
        Check(
            "L1 grasp springs",
            "L1",
            springs["wrench"],
            SPRING_BUDGET,
            "1",
            label,
            "max |Rust - MuJoCo| / max(1, |MuJoCo|) of the pad wrenches on random states",
        )  # fmt: skip
    )
    checks.append(
        Check(
            "L1 grasp pad velocity",
            "L1",
            springs["pad velocity"],
            VELOCITY_BUDGET,
            "1",
            label,
            "the pads' velocity the springs use against MuJoCo's",
        )  # fmt: skip
    )
    for c in l2_checks(sc, duration):
        c.scenario = label
        checks.append(c)
    return checks, sc


def scene_path(arg: str) -> Path:
    """A scene given on the command line: the file when it exists, else the shipped scene of
    that name (``two_pandas_box_rigid`` or ``two_pandas_box_rigid.json``, under
    ``models/scenes/``), else the path as given (the loader then names it as missing)."""
    from dualarm.paths import MODELS

    p = Path(arg)
    if p.exists():
        return p
    name = p.name if p.suffix == ".json" else f"{p.name}.json"
    shipped = MODELS / "scenes" / name
    return shipped if shipped.is_file() else p


def cli(args: argparse.Namespace) -> int:
    """``dualarm check-scene``: run, print, write ``--out`` and ``--junit``; the exit code."""

    from dualarm.errors import ValidationError
    from dualarm.gate.checks import print_checks, summary
    from dualarm.outputs import ci
    from dualarm.outputs.staging import check_replaceable
    from dualarm.spatial.arm_check import finish

    if not (1 <= args.states <= 100_000):
        raise ValidationError(f"--states = {args.states}: need 1..100000")
    if not (0.005 <= args.duration <= 10.0):
        raise ValidationError(f"--duration = {args.duration}: need 0.005..10 s")
    out = Path(args.out) if args.out else None
    if out is not None:
        check_replaceable(out, "scene-check")
    if args.junit:
        ci.check_junit_target(Path(args.junit))
    t0 = time.perf_counter()
    args.scene = scene_path(args.scene)
    checks, sc = run(args.scene, args.states, args.duration, args.seed)
    doc = {
        "schema": "dualarm.scene-check/1",
        "suite": "check-scene",
        "file": str(args.scene),
        "grasp": str(sc.grasp),
        "arms": [{"file": str(f), "hand": h} for f, h in zip(sc.files, sc.hands, strict=True)],
        "q0": [q.tolist() for q in sc.q],
        "states": args.states,
        "duration": args.duration,
        "seed": args.seed,
        "wall_s": time.perf_counter() - t0,
        "summary": summary(checks),
        "checks": [c.to_json() for c in checks],
    }
    print_checks(checks)
    return finish(doc, checks, out, "scene-check", args.junit, f"{args.scene} ({sc.grasp} grasp)")
