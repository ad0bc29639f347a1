"""Level L2: open loop, the Rust plant and MuJoCo under the same fixed torque profile.

``free arms``
    The bare arms: connects off, each pad at its spring's rest and the object at rest (they are
    then static: nothing loose on a spring), MuJoCo against the Rust free-arm RK4
    (:meth:`dualarm.Arm.free_motion`). Floor: both plants' step halving.
``closed chain``
    Arms, pads and object, from the initial grasp, under the torque that holds the initial
    squeeze (``J^T F_0``) plus the profile: the Rust closed-chain plant against MuJoCo pads.
    Floor: step halving and the stiff-connect rerun (:mod:`dualarm.gate.floor`), so the budget
    follows the squeeze force the soft connect carries instead of false-failing stiff grasps.

Every MuJoCo call is guarded: a warning ends the check with its name (a failed check, not a
crash).
"""

from __future__ import annotations

from collections.abc import Callable
from os import PathLike
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dualarm._core import Model, Scenario

import mujoco
import numpy as np

import dualarm
from dualarm import parallel
from dualarm.gate import localize
from dualarm.gate.checks import Check
from dualarm.gate.floor import Signal, completed_check, floor_checks
from dualarm.reference.mujoco_plant import MujocoPlant
from dualarm.reference.settings import RunSettings

FREE_SIGNALS = [Signal("joints", "q", None, "rad")]
CHAIN_SIGNALS = [
    Signal("joints", "q", slice(None), "rad"),
    Signal("object position", "phi", slice(0, 2), "m"),
    Signal("object angle", "phi", slice(2, 3), "rad"),
]


def torque_profile(t: float, n: int, hold: np.ndarray | None = None) -> np.ndarray:
    """Fixed open-loop torques (N m): ``hold + 0.1 sin(2 pi (0.7 + 0.3 k) t + k)`` per joint
    (moves the paper chain's joints by up to 0.14 rad in 1 s)."""
    k = np.arange(n)
    tau = 0.1 * np.sin(2 * np.pi * (0.7 + 0.3 * k) * t + k)
    result: np.ndarray = tau if hold is None else tau + hold
    return result


def torque_table(steps: int, dt: float, n: int, hold: np.ndarray | None = None) -> np.ndarray:
    """:func:`torque_profile` at ``t = k dt`` for ``k < steps``: one row per period (N m)."""
    return np.array([torque_profile(k * dt, n, hold) for k in range(steps)]).reshape(steps, n)


def jacobian_transpose_times(model: Model, q: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Stacked ``J_i(q_i)^T f_i`` (N m, :meth:`dualarm.Arm.jacobian_transpose_times`) for
    stacked joint angles ``q`` (extra entries, e.g. the object pose, are ignored) and
    per-contact forces ``f = [f1x, f1y, f2x, f2y]`` (N); a rigid grasp's
    ``f = [f1x, f1y, n1, f2x, f2y, n2]`` (N, N m) through the 3-row ``J``."""
    m = model.object.task_dim  # rows of f per contact, from the grasp
    parts, o = [], 0
    for i, arm in enumerate(model.arms):
        qi = np.asarray(q[o : o + arm.n], dtype=float)
        fi = np.asarray(f[m * i : m * i + m])
        if model.object.rigid:  # force and moment through the 3-row J
            parts.append(arm.jacobian(qi, m).T @ fi)
        else:
            parts.append(arm.jacobian_transpose_times(qi, fi))
        o += arm.n
    return np.concatenate(parts)


def _mujoco_free(
    s: Scenario,
    steps: int,
    substeps: int,
    model: Model | None,
    mjcf_file: str | PathLike[str] | None,
) -> dict[str, Any]:
    plant = MujocoPlant(s, "pads", model=model, substeps=substeps, mjcf_file=mjcf_file)
    m, d = plant.m, plant.d
    m.eq_active0[:] = 0
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.eq_active[:] = 0
    d.qpos[plant.el.pad_q] = 0.0  # pads at their springs' rest
    d.qvel[:] = 0.0
    plant.guard(mujoco.mj_forward)
    n = plant.n
    x, fail = plant.replay(torque_table(steps, s.dt, n))
    q = np.ascontiguousarray(x[:, :n])
    return {"t": np.arange(len(q)) * s.dt, "q": q, "failure": fail}


def _rust_free(s: Scenario, steps: int, q0: np.ndarray, substeps: int) -> dict[str, Any]:
    n = len(q0)
    tau = torque_table(steps, s.dt, n)
    q = np.zeros((steps, n))
    o = 0
    for arm in s.model.arms:
        q[:, o : o + arm.n] = arm.free_motion(
            q0[o : o + arm.n], s.dt, np.ascontiguousarray(tau[:, o : o + arm.n]), 0.0, substeps
        )
        o += arm.n
    return {"t": np.arange(steps) * s.dt, "q": q, "failure": None}


def free_arm_runs(
    s: Scenario,
    duration: float,
    reference: RunSettings,
    model: Model | None = None,
    mjcf_file: str | PathLike[str] | None = None,
) -> dict[str, Any]:
    """Traces of the free-arms comparison (keys as :func:`dualarm.gate.floor.floor_of` needs)."""
    steps = int(round(duration / s.dt))
    sub = reference.substeps
    mj, mj_half = parallel.run_all(
        [
            lambda: _mujoco_free(s, steps, sub, model, mjcf_file),
            lambda: _mujoco_free(s, steps, 2 * sub, model, mjcf_file),
        ]
    )
    q0 = mj["q"][0]
    return {
        "rust": _rust_free(s, steps, q0, s.substeps),
        "rust_half": _rust_free(s, steps, q0, 2 * s.substeps),
        "mujoco": mj,
        "mujoco_half": mj_half,
    }


def _chain(
    plant_step: Callable[[np.ndarray], object],
    state: Callable[[], np.ndarray],
    steps: int,
    dt: float,
    n: int,
    hold: np.ndarray | None,
) -> dict[str, Any]:
    q = np.zeros((steps, n))
    phi = np.zeros((steps, 3))
    fail = None
    for k in range(steps):
        x = state()
        q[k], phi[k] = x[:n], x[n : n + 3]
        try:
            plant_step(torque_profile(k * dt, n, hold))
        except dualarm.DualArmError as e:  # a MuJoCo warning or a Rust plant failure
            fail, q, phi = str(e), q[: k + 1], phi[: k + 1]
            break
    return {"t": np.arange(len(q)) * dt, "q": q, "phi": phi, "failure": fail}


def chain_runs(
    s: Scenario,
    duration: float,
    reference: RunSettings,
    model: Model | None = None,
    mjcf_file: str | PathLike[str] | None = None,
) -> dict[str, Any]:
    """Traces of the closed-chain comparison."""
    steps = int(round(duration / s.dt))
    sub = reference.substeps
    rp = dualarm.RustPlant(s)
    st = rp.state()
    n = sum(a.n for a in s.model.arms)
    hold = jacobian_transpose_times(s.model, st["x"], st["F"])

    def rust(substeps: int, plant_model: Model | None = None) -> dict[str, Any]:
        p = dualarm.RustPlant(s.with_substeps(substeps), plant_model)
        return _chain(p.step, lambda: p.state()["x"], steps, s.dt, n, hold)

    def mj(substeps: int, scale: float = 1.0) -> dict[str, Any]:
        p = MujocoPlant(
            s, "pads", model=model, substeps=substeps, mjcf_file=mjcf_file, connect_scale=scale
        )
        x, fail = p.replay(torque_table(steps, s.dt, n, hold))
        t = np.arange(len(x)) * s.dt
        q, phi = np.ascontiguousarray(x[:, :n]), np.ascontiguousarray(x[:, n : n + 3])
        return {"t": t, "q": q, "phi": phi, "failure": fail}

    factor = reference.connect_factor
    mj_runs = parallel.run_all([lambda: mj(sub), lambda: mj(2 * sub), lambda: mj(2 * sub, factor)])
    return {
        "rerun": lambda plant_model: rust(s.substeps, plant_model),
        "rust": rust(s.substeps),
        "rust_half": rust(2 * s.substeps),
        "mujoco": mj_runs[0],
        "mujoco_half": mj_runs[1],
        "mujoco_stiff": mj_runs[2],
    }


def l2_checks(
    s: Scenario,
    budgets: dict[str, Any],
    reference: RunSettings,
    scale: float,
    model: Model | None = None,
    mjcf_file: str | PathLike[str] | None = None,
) -> list[Check]:
    """Level L2 checks for one scenario's model (free arms, closed chain)."""
    dur = float(budgets["duration"])
    steps = int(round(dur / s.dt))
    checks = []
    for label, fn, sigs in (
        ("free arms", free_arm_runs, FREE_SIGNALS),
        ("closed chain", chain_runs, CHAIN_SIGNALS),
    ):
        r = fn(s, dur, reference, model=model, mjcf_file=mjcf_file)
        prefix = f"L2 {label}"
        cs = floor_checks(prefix, "L2", s.name, sigs, r, budgets[label.replace(" ", "_")], scale)
        if "rerun" in r:
            localize.attach_suspects(cs, sigs, s, r, r["rerun"])
        checks += cs
        checks.append(completed_check(prefix, "L2", s.name, r, steps))
    return checks
