"""Comparisons of traces and the checks of levels L2, L3 and L4 (ARCHITECTURE.md).

Traces are dicts of numpy arrays on the same time grid (one row per control period), as
:func:`dualarm.simulate` and :func:`dualarm.mujoco_plant.run_mujoco` return them. Every check
is a :class:`dualarm.checks.Check` with its value next to its budget.
"""

from __future__ import annotations

import mujoco
import numpy as np

import dualarm
from dualarm.checks import Check
from dualarm.mujoco_plant import MujocoPlant, inward_normals

#: Signals compared between two traces: name -> (trace key, columns or None for all).
SIGNALS = {
    "object position": ("phi", slice(0, 2)),
    "object angle": ("phi", slice(2, 3)),
    "V_I": ("V_I", None),
    "joints": ("q", None),
    "joint rates": ("qd", None),
    "torques": ("tau", None),
    "null velocities": ("n_dot", None),
    "penetration": ("delta", None),
}


def common_rows(a: dict, b: dict) -> int:
    """Rows both traces have (a failed run is shorter)."""
    return min(len(a["t"]), len(b["t"]))


def diff_stats(a: dict, b: dict, t_from: float = 0.0) -> dict[str, dict[str, float]]:
    """Per signal, max and RMS of ``|a - b|`` over rows with ``t >= t_from``."""
    n = common_rows(a, b)
    mask = a["t"][:n] >= t_from - 1e-12
    out = {}
    for name, (key, cols) in SIGNALS.items():
        da = a[key][:n][mask]
        db = b[key][:n][mask]
        if cols is not None:
            da, db = da[:, cols], db[:, cols]
        d = np.abs(da - db)
        out[name] = {
            "max": float(d.max()) if d.size else float("nan"),
            "rms": float(np.sqrt(np.mean(d**2))) if d.size else float("nan"),
        }
    return out


# --------------------------------------------------------------------------------------
# L2: open loop under a fixed torque profile


def torque_profile(t: float, n: int, hold: np.ndarray | None = None) -> np.ndarray:
    """Fixed open-loop torques (N m): ``hold + 0.1 sin(2 pi (0.7 + 0.3 k) t + k)`` per joint.

    On the paper chain this moves the joints by up to 0.14 rad in 1 s; the Rust - MuJoCo
    difference grows with the motion (measured: 1.0e-6 rad at 0.14 rad, 3.0e-6 at 0.46 rad,
    from the soft connect's 5e-8 m violation)."""
    k = np.arange(n)
    tau = 0.1 * np.sin(2 * np.pi * (0.7 + 0.3 * k) * t + k)
    return tau if hold is None else tau + hold


def free_arms_rk4(model, q0: np.ndarray, dt: float, steps: int) -> np.ndarray:
    """Integrate the bare arms (no object, no pads) ``M q_dd + h = tau`` by RK4 with the
    torque of :func:`torque_profile` held over each period; returns ``q`` per period."""
    arms = model.arms
    n = sum(a.n for a in arms)
    q = q0.copy()
    qd = np.zeros(n)
    out = np.zeros((steps, n))

    def acc(q, qd, tau):
        a = np.zeros(n)
        o = 0
        for arm in arms:
            s = slice(o, o + arm.n)
            a[s] = np.linalg.solve(arm.mass_matrix(q[s]), tau[s] - arm.bias(q[s], qd[s]))
            o += arm.n
        return a

    for k in range(steps):
        out[k] = q
        tau = torque_profile(k * dt, n)
        k1v, k1a = qd, acc(q, qd, tau)
        k2v, k2a = qd + 0.5 * dt * k1a, acc(q + 0.5 * dt * k1v, qd + 0.5 * dt * k1a, tau)
        k3v, k3a = qd + 0.5 * dt * k2a, acc(q + 0.5 * dt * k2v, qd + 0.5 * dt * k2a, tau)
        k4v, k4a = qd + dt * k3a, acc(q + dt * k3v, qd + dt * k3a, tau)
        q = q + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        qd = qd + dt / 6 * (k1a + 2 * k2a + 2 * k3a + k4a)
    return out


def l2_free_arms(scenario, duration: float, model=None) -> float:
    """Max |q_Rust - q_MuJoCo| (rad) of the free arms (connects off) over ``duration``."""
    plant = MujocoPlant(scenario, "pads", model=model)
    m, d = plant.m, plant.d
    m.eq_active0[:] = 0
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.eq_active[:] = 0
    mujoco.mj_forward(m, d)
    steps = int(round(duration / scenario.dt))
    n = plant.n
    q0 = d.qpos[plant.qadr[:n]].copy()
    rust = free_arms_rk4(scenario.model, q0, scenario.dt, steps)
    worst = 0.0
    for k in range(steps):
        worst = max(worst, float(np.max(np.abs(d.qpos[plant.qadr[:n]] - rust[k]))))
        d.ctrl[:] = torque_profile(k * scenario.dt, n)
        mujoco.mj_step(m, d)
    return worst


def l2_closed_chain(scenario, duration: float, model=None) -> dict[str, float]:
    """Rust closed chain vs MuJoCo pads under the fixed torque profile around the torque that
    holds the initial squeeze (``J^T F_0``). Max differences of joints (rad), object position
    (m) and angle (rad) over ``duration``."""
    rust = dualarm.RustPlant(scenario)
    mj = MujocoPlant(scenario, "pads", model=model)
    st = rust.state()
    n = mj.n
    hold = jacobian_transpose_times(scenario.model, st["x"], st["F"])
    steps = int(round(duration / scenario.dt))
    worst = {"joints": 0.0, "object position": 0.0, "object angle": 0.0}
    for k in range(steps):
        xr = rust.state()["x"]
        xm = mj.x()
        worst["joints"] = max(worst["joints"], float(np.max(np.abs(xr[:n] - xm[:n]))))
        worst["object position"] = max(
            worst["object position"], float(np.max(np.abs(xr[n : n + 2] - xm[n : n + 2])))
        )
        worst["object angle"] = max(worst["object angle"], float(abs(xr[n + 2] - xm[n + 2])))
        tau = torque_profile(k * scenario.dt, n, hold)
        rust.step(tau)
        mj.step(tau)
    return worst


def l2_checks(scenario, budgets: dict, scale: float, model=None) -> list[Check]:
    """Level L2 checks for one scenario's model (free arms, closed chain)."""
    dur = float(budgets["duration"])
    free = l2_free_arms(scenario, dur, model)
    cc = l2_closed_chain(scenario, dur, model)
    detail = f"open loop, fixed torque profile, {dur} s, RK4 at {scenario.dt} s"
    checks = [
        Check(
            "L2 free arms joints",
            "L2",
            free,
            budgets["free_arms_joints"] * scale,
            "rad",
            scenario.name,
            detail,
        )
    ]
    for key, unit in (("joints", "rad"), ("object position", "m"), ("object angle", "rad")):
        checks.append(
            Check(
                f"L2 closed chain {key}",
                "L2",
                cc[key],
                budgets[f"closed_chain_{key.replace(' ', '_')}"] * scale,
                unit,
                scenario.name,
                detail,
            )
        )
    return checks


# --------------------------------------------------------------------------------------
# L3: closed loop, Rust plant vs MuJoCo


L3_KEYS = (
    ("object position", "object_position", "m"),
    ("object angle", "object_angle", "rad"),
    ("V_I", "V_I", "N"),
    ("joints", "joints", "rad"),
    ("torques", "torques", "N m"),
)


def l3_checks(
    name: str, variant: str, rust: dict, mj: dict, budgets: dict, scale: float
) -> list[Check]:
    """Level L3 checks: max differences over the run (``V_I`` after ``V_I_from`` s); a run
    that stopped early fails its completeness check."""
    b = budgets[variant]
    gate = bool(b.get("gate", True))
    stats = diff_stats(rust, mj)
    vi = diff_stats(rust, mj, t_from=float(b["V_I_from"]))["V_I"]
    checks = []
    for label, key, unit in L3_KEYS:
        val = vi["max"] if key == "V_I" else stats[label]["max"]
        extra = f" after {b['V_I_from']} s" if key == "V_I" else ""
        checks.append(
            Check(
                f"L3 {variant} {label}",
                "L3",
                val,
                b[key] * scale,
                unit,
                name,
                f"max |Rust - MuJoCo|{extra}",
                gate=gate,
            )
        )
    complete = common_rows(rust, mj) / max(len(rust["t"]), 1)
    why = mj.get("failure") or rust.get("failure") or ""
    checks.append(
        Check(
            f"L3 {variant} run completed",
            "L3",
            1.0 - complete,
            0.0,
            "",
            name,
            why or "both runs reached t_end",
            gate=gate,
        )
    )
    return checks


# --------------------------------------------------------------------------------------
# L4: the paper's claims on a trace


def l4_checks(
    name: str,
    plant: str,
    tr: dict,
    no_null: dict | None,
    budgets: dict,
    scale: float,
    gate: bool = True,
) -> list[Check]:
    """The paper's claims (closed-loop issue) evaluated on one trace."""
    b = budgets
    pre = f"L4 {plant}"
    checks = []
    if tr.get("failure") or len(tr["t"]) == 0:
        checks.append(
            Check(
                f"{pre} run completed",
                "L4",
                1.0,
                0.0,
                "",
                name,
                tr.get("failure") or "empty",
                gate=gate,
            )
        )
        return checks
    e = tr["e"][-1]
    checks.append(
        Check(
            f"{pre} final position error",
            "L4",
            float(np.hypot(e[0], e[1])),
            b["final_position"] * scale,
            "m",
            name,
            "|e_xy| at t_end",
            gate=gate,
        )
    )
    checks.append(
        Check(
            f"{pre} final angle error",
            "L4",
            float(abs(e[2])),
            b["final_angle"] * scale,
            "rad",
            name,
            "|e_theta| at t_end",
            gate=gate,
        )
    )
    mask = tr["t"] >= b["V_I_settle_time"] - 1e-12
    settle = float(np.max(np.abs(tr["V_I"][mask] - tr["V_Id"][mask])))
    checks.append(
        Check(
            f"{pre} V_I within 1%",
            "L4",
            settle,
            b["V_I_settle"] * scale,
            "N",
            name,
            f"max |V_I - V_Id| after {b['V_I_settle_time']} s",
            gate=gate,
        )
    )
    checks.append(
        Check(
            f"{pre} final V_I",
            "L4",
            float(abs(tr["V_I"][-1, 0] - tr["V_Id"][-1, 0])),
            b["final_V_I"] * scale,
            "N",
            name,
            "|V_I - V_Id| at t_end",
            gate=gate,
        )
    )
    checks.append(
        Check(
            f"{pre} min penetration",
            "L4",
            float(tr["delta"].min()),
            b["min_delta"] / scale,
            "m",
            name,
            "contact kept (delta > 0)",
            kind="min",
            gate=gate,
        )
    )
    w0, w1 = tr["w"][0], tr["w"][-1]
    gain = float(np.min(w1 / w0 - 1.0))
    checks.append(
        Check(
            f"{pre} manipulability gain",
            "L4",
            gain,
            b["w_gain_min"] / scale,
            "",
            name,
            "min over arms of w_end / w_0 - 1 (EQUATIONS.md: +65%)",
            kind="min",
            gate=gate,
        )
    )
    if no_null is not None and not no_null.get("failure"):
        adv = float(np.min(w1 - no_null["w"][-1]))
        checks.append(
            Check(
                f"{pre} null motion beats kappa = 0",
                "L4",
                adv,
                b["w_advantage_min"] / scale,
                "m^2",
                name,
                "min over arms of w_end - w_end(kappa = 0)",
                kind="min",
                gate=gate,
            )
        )
    mask = tr["t"] >= b["null_from"] - 1e-12
    scale_nd = float(np.max(np.abs(tr["n_dot_d"]))) or 1.0
    trk = float(np.max(np.abs(tr["n_dot"][mask] - tr["n_dot_d"][mask]))) / scale_nd
    checks.append(
        Check(
            f"{pre} null velocity tracking",
            "L4",
            trk,
            b["null_tracking"] * scale,
            "",
            name,
            f"max |n_dot - n_dot_d| / max |n_dot_d| after {b['null_from']} s",
            gate=gate,
        )
    )
    return checks


def jacobian_transpose_times(model, q, f) -> np.ndarray:
    """Stacked ``J_i(q_i)^T f_i`` (N m) for stacked joint angles ``q`` (extra entries, e.g.
    the object pose, are ignored) and per-contact forces ``f = [f1x, f1y, f2x, f2y]`` (N)."""
    out = np.zeros(sum(a.n for a in model.arms))
    o = 0
    for i, arm in enumerate(model.arms):
        out[o : o + arm.n] = arm.jacobian(q[o : o + arm.n]).T @ f[2 * i : 2 * i + 2]
        o += arm.n
    return out


def static_squeeze_forces(scenario) -> dict[str, float]:
    """Static squeeze: at the initial grasp, at rest, with the torques ``J^T (K delta_0 nu)``
    that hold it, the MuJoCo pads plant's measured normal forces against ``K delta`` (N) and
    ``J^T f`` against ``qfrc_constraint`` on the arm joints (N m)."""
    plant = MujocoPlant(scenario, "pads")
    k_stiff = scenario.model.contact["K_stiff"]
    nu = inward_normals(plant.x()[-1])
    delta = plant.delta()
    spring = (k_stiff * delta[:, None] * nu).reshape(4)
    plant.d.ctrl[:] = jacobian_transpose_times(scenario.model, plant.x(), spring)
    mujoco.mj_forward(plant.m, plant.d)
    f = plant.forces()
    fn = np.sum(f.reshape(2, 2) * nu, axis=1)
    # the arm feels -f (f on the object): qfrc_constraint = -J^T f on the arm joints
    jtf = -jacobian_transpose_times(scenario.model, plant.x(), f)
    jtf_err = float(np.max(np.abs(jtf - plant.d.qfrc_constraint[plant.arm_dofs])))
    return {
        "normal_force_error": float(np.max(np.abs(fn - k_stiff * delta))),
        "jtf_error": jtf_err,
        "normal_force": float(fn.mean()),
    }
