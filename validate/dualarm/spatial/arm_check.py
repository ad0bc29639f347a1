"""``dualarm check-arm FILE --hand NAME``: L1 for one real arm. The Rust spatial arm
(:func:`dualarm.spatial.arms.load_arm`, parameters read from the compiled model) against MuJoCo's
own
functions on random states within the joint ranges:

- hand pose (``site_xpos``/``xpos``, ``site_xmat``/``xmat`` after ``mj_forward``),
- the hand Jacobian (``mj_jacSite`` or ``mj_jacBody``), ``J_dot q_dot`` (``mj_jacDot`` times
  ``qvel``),
- the mass matrix (``mj_fullM``, the arm's rows and columns), the bias with gravity
  (``qfrc_bias``) and the passive forces (``qfrc_passive``),

each as the largest difference over the states relative to the quantity's largest entry (or 1),
against a budget of :data:`BUDGET`. The other joints of the model sit at ``qpos0`` and rest.
Joint friction loss is not part of the smooth dynamics: the joints that have it are listed, and
nothing of it is compared.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import mujoco

    from dualarm.gate.checks import Check
    from dualarm.spatial.arms import Arm3

import math
import time

import numpy as np

from dualarm.gate.checks import Check, nan_max, print_checks
from dualarm.spatial.arms import random_states

#: Relative budget of every quantity: the measured floor is 4e-16 to 1.1e-14 (ten arms from
#: robosuite, dm-control and gym-aloha, 1000 states each; round-off of the two evaluation
#: orders), and a 0.1 % error in one link's mass, centre of mass or inertia, or one joint's
#: armature, shows as 1e-7 to 1e-3 (tests/test_arms.py).
BUDGET = 1e-12
#: The quantities compared, in report order, with their units.
QUANTITIES = {
    "tip": "m",
    "rotation": "1",
    "J": "m or 1 per joint unit",
    "Jdot qd": "m/s^2, rad/s^2",
    "M": "kg m^2",
    "h": "N m",
    "passive": "N m",
}


def reference(
    m: mujoco.MjModel,
    d: mujoco.MjData,
    arm: Arm3,
    q: np.ndarray,
    qd: np.ndarray,
    base: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, Any]:
    """MuJoCo's values of every quantity at ``(q, qd)`` (arm joints set, every other joint at
    ``qpos0`` and rest); with ``base = (R, p)`` (the arm placed at that pose in the world, the
    model's gravity already turned into the base frame, :func:`placed`), the kinematic ones
    carried into the world."""
    import mujoco

    info = arm.info
    d.qpos[:] = m.qpos0
    d.qvel[:] = 0.0
    d.qpos[info["qpos"]] = q
    d.qvel[info["dof"]] = qd
    mujoco.mj_forward(m, d)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    obj = mujoco.mjtObj
    if arm.hand_kind == "site":
        sid = mujoco.mj_name2id(m, obj.mjOBJ_SITE, arm.hand_name)
        xp, xm, bid = d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3), m.site_bodyid[sid]
        mujoco.mj_jacSite(m, d, jp, jr, sid)
    else:
        bid = mujoco.mj_name2id(m, obj.mjOBJ_BODY, arm.hand_name)
        xp, xm = d.xpos[bid].copy(), d.xmat[bid].reshape(3, 3)
        mujoco.mj_jacBody(m, d, jp, jr, bid)
    jpd, jrd = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacDot(m, d, jpd, jrd, xp, bid)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    dof = info["dof"]
    out = {
        "tip": xp,
        "rotation": xm.copy(),
        "J": np.vstack([jp, jr])[:, dof],
        "Jdot qd": np.concatenate([jpd @ d.qvel, jrd @ d.qvel]),
        "M": full[np.ix_(dof, dof)],
        "h": d.qfrc_bias[dof].copy(),
        "passive": d.qfrc_passive[dof].copy(),
    }
    if base is not None:
        rb, pb = base
        out["tip"] = rb @ out["tip"] + pb
        out["rotation"] = rb @ out["rotation"]
        six = np.kron(np.eye(2), rb)
        out["J"], out["Jdot qd"] = six @ out["J"], six @ out["Jdot qd"]
    return out


def placed(
    m: mujoco.MjModel,
    base_pos: Sequence[float] | np.ndarray | None = None,
    base_quat: Sequence[float] | np.ndarray | None = None,
) -> tuple[mujoco.MjModel, tuple[np.ndarray, np.ndarray] | None]:
    """``(model, base)`` for :func:`reference` of an arm placed at a base pose: a copy of
    ``m`` whose gravity is the world's seen from the base (an arm turned in the world feels
    gravity turned the other way in its own frame), and ``(R, p)``; ``(m, None)`` without a
    pose."""
    import copy

    from dualarm.spatial.arms import quat_matrix

    if base_pos is None and base_quat is None:
        return m, None
    r = quat_matrix(base_quat if base_quat is not None else (1.0, 0.0, 0.0, 0.0))
    mb = copy.copy(m)
    mb.opt.gravity[:] = r.T @ m.opt.gravity
    p = np.asarray(base_pos if base_pos is not None else (0.0, 0.0, 0.0), float)
    return mb, (r, p)


def ours(arm: Arm3, q: np.ndarray, qd: np.ndarray) -> dict[str, Any]:
    """The Rust spatial arm's values of every quantity at ``(q, qd)``."""
    p, r = arm.hand(q)
    return {
        "tip": p,
        "rotation": r,
        "J": arm.jacobian(q),
        "Jdot qd": arm.jacobian_dot_times(q, qd),
        "M": arm.mass_matrix(q),
        "h": arm.bias(q, qd),
        "passive": arm.passive(q, qd),
    }


def worst_differences(
    m: mujoco.MjModel,
    arm: Arm3,
    count: int,
    seed: int = 0,
    base: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, float]:
    """Per quantity, the largest ``|Rust - MuJoCo|`` over ``count`` states relative to the
    quantity's largest entry (or 1); ``base`` as :func:`reference`."""
    import mujoco

    d = mujoco.MjData(m)
    worst = dict.fromkeys(QUANTITIES, 0.0)
    for q, qd in random_states(arm, count, seed):
        ref, got = reference(m, d, arm, q, qd, base), ours(arm, q, qd)
        for k in worst:
            scale = max(1.0, float(np.abs(ref[k]).max()))
            worst[k] = nan_max(worst[k], float(np.abs(got[k] - ref[k]).max()) / scale)
    return worst


def run(
    path: str | PathLike[str],
    hand: str,
    count: int = 1000,
    seed: int = 0,
    base_pos: Sequence[float] | np.ndarray | None = None,
    base_quat: Sequence[float] | np.ndarray | None = None,
) -> tuple[list[Check], Arm3, dict[str, Any] | None]:
    """The checks of one arm file (a list of :class:`~dualarm.gate.checks.Check`) and the arm."""
    from dualarm.spatial.arms import arm_params, build, compile_model

    m = compile_model(path)
    params, kind, info = arm_params(m, hand, str(path), base_pos, base_quat)
    arm = build(params, hand, kind, info)
    m_ref, base = placed(m, base_pos, base_quat)
    worst = worst_differences(m_ref, arm, count, seed, base)
    label = f"{arm.source}:{hand}"
    jnt = arm.info["joints"]
    sprung = any(m.jnt_stiffness[j] > 0 for j in jnt) or any(
        m.dof_damping[d] > 0 for d in arm.info["dof"]
    )
    checks = []
    for k, v in worst.items():
        detail = f"max |Rust - MuJoCo| / max(1, max |MuJoCo|) over {count} states ({QUANTITIES[k]})"
        if k == "passive" and not sprung:  # 0 against 0: it could not fail
            why = "no spring or damper on the arm's joints: both sides are zero"
            checks.append(Check.not_applicable(f"L1 arm {k}", "L1", BUDGET, "1", label, why))
        else:
            checks.append(Check(f"L1 arm {k}", "L1", v, BUDGET, "1", label, detail))
    failed = any(c.severity == "fail" for c in checks if c.name in ("L1 arm M", "L1 arm h"))
    return checks, arm, (suspects(m_ref, arm, params, seed) if failed else None)


def suspects(m: mujoco.MjModel, arm: Arm3, params: dict[str, Any], seed: int = 0) -> dict[str, Any]:
    """Which parameter of the Rust arm's reading explains its difference from MuJoCo in ``M``
    and ``h`` (the suspects method of ``compare-arms``,
    :class:`dualarm.spatial.compare_arms.Suspects`,
    with MuJoCo's values as the target) on the first states of the check."""
    import mujoco

    from dualarm.spatial.compare_arms import STATES, Suspects

    sus = Suspects(params, arm.hand_name, arm.hand_kind, arm.info, random_states(arm, STATES, seed))
    d = mujoco.MjData(m)
    target = []
    for q, qd in sus.states:
        ref = reference(m, d, arm, q, qd)
        target += [ref["M"].ravel(), ref["h"]]
    return sus.explain(np.concatenate(target))


def document(
    checks: list[Check], arm: Arm3, count: int, seed: int, wall_s: float
) -> dict[str, Any]:
    """The ``arm_check.json`` document (schema ``dualarm.arm-check/1``)."""
    from dualarm.gate.checks import summary

    fl = [
        {"joint": n, "frictionloss": float(f)}
        for n, f in zip(arm.joint_names, arm.frictionloss, strict=True)
        if f > 0
    ]
    return {
        "schema": "dualarm.arm-check/1",
        "suite": "check-arm",
        "file": arm.source,
        "hand": arm.hand_name,
        "joints": arm.joint_names,
        "locked_joints": arm.info["locked_joints"],
        "frictionloss_not_compared": fl,
        "states": count,
        "seed": seed,
        "wall_s": wall_s,
        "summary": summary(checks),
        "checks": [c.to_json() for c in checks],
    }


def cli(args: argparse.Namespace) -> int:
    """``dualarm check-arm``: run, print, write ``--out`` and ``--junit``; the exit code."""
    from pathlib import Path

    from dualarm.errors import ValidationError
    from dualarm.outputs import ci
    from dualarm.outputs.staging import check_replaceable

    if not (1 <= args.states <= 100_000):
        raise ValidationError(f"--states = {args.states}: need 1..100000")
    base_pos = base_quat = None
    if args.base:
        try:
            vals = [float(x) for x in args.base.split(",")]
        except ValueError:
            vals = []
        if len(vals) != 7:
            raise ValidationError(f"--base {args.base}: expected x,y,z,qw,qx,qy,qz")
        if not all(math.isfinite(v) for v in vals):
            raise ValidationError(f"--base {args.base}: every value must be finite")
        base_pos, base_quat = vals[:3], vals[3:]
    out = Path(args.out) if args.out else None
    if out is not None:
        check_replaceable(out, "arm-check")
    if args.junit:
        ci.check_junit_target(Path(args.junit))
    t0 = time.perf_counter()
    checks, arm, found = run(args.file, args.hand, args.states, args.seed, base_pos, base_quat)
    doc = document(checks, arm, args.states, args.seed, time.perf_counter() - t0)
    print_checks(checks)
    if found is not None:
        from dualarm.spatial.compare_arms import print_suspects

        print_suspects(found, "read", "MuJoCo's dynamics")
        doc["suspects"] = [
            {k: sp[k] for k in ("parameter", "model", "mujoco", "relative", "explained", "unit")}
            for sp in found["suspects"][:5]
        ]
    if doc["frictionloss_not_compared"]:
        names = ", ".join(x["joint"] for x in doc["frictionloss_not_compared"])
        print(f"note: friction loss (not part of the smooth dynamics, not compared): {names}")
    if doc["locked_joints"]:
        print(f"note: joints off the chain, held at qpos0: {', '.join(doc['locked_joints'])}")
    return finish(doc, checks, out, "arm-check", args.junit,
                  f"{arm.source} ({arm.n} joints, hand {arm.hand_name})")  # fmt: skip


def finish(
    doc: dict[str, Any],
    checks: list[Check],
    out: Path | None,
    kind: str,
    junit: Path | None,
    label: str,
) -> int:
    """The end of a check command (``check-arm``, ``check-scene``): ``doc`` into ``out``
    (staged, as ``<kind>.json`` with ``-`` as ``_``), the JUnit file, the summary line after
    ``label``; the exit code (1 when a gating check failed)."""
    import json
    from pathlib import Path

    from dualarm.gate.checks import summary, summary_line
    from dualarm.outputs import ci
    from dualarm.outputs.staging import staged_dir

    if out is not None:
        name = f"{kind.replace('-', '_')}.json"
        with staged_dir(out, kind) as tmp:
            (tmp / name).write_text(json.dumps(doc, indent=1) + "\n")
        print(f"report: {out / name}")
    if junit:
        ci.write_junit(doc, Path(junit))
    print(f"{label}: {summary_line(summary(checks))}")
    return 1 if summary(checks)["verdict"] == "fail" else 0
