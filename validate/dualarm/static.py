"""Level L1: static cross-check of the Rust model against the compiled MuJoCo model.

On random joint states of each arm, compares tip position (``site_xpos``), the tip Jacobian
(``mj_jacSite``), ``J_dot q_dot`` (``mj_jacDot``), the joint-space inertia (``mj_fullM``) and
the bias forces (``qfrc_bias``) with the Rust arm; and the compiled masses, inertias and link
lengths with the JSON. All in the world frame, SI units.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from dualarm import mjcf

#: Quantities compared per arm, in report order.
QUANTITIES = ("tip", "J", "Jdot_qdot", "M", "h")
#: Object quantities: the wrench of contact forces (``W F`` vs ``mj_applyFT`` at the contact
#: points) and the internal forces (``W B V`` must be zero in MuJoCo too).
OBJECT_QUANTITIES = ("W", "WB")


@dataclass
class StaticResult:
    """Max absolute Rust - MuJoCo difference of each quantity, per arm, over ``n_states``."""

    variant: str
    n_states: int
    max_abs: dict[str, float]  # "arm1.tip" -> value
    parameters_max_abs: float  # compiled masses/inertias/lengths vs JSON


def joint_indices(m: mujoco.MjModel, arm: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """qpos and dof addresses of arm ``arm`` (1-based) joints ``arm{arm}_j1..n``."""
    ids = [
        mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"arm{arm}_j{k}") for k in range(1, n + 1)
    ]
    return np.array([m.jnt_qposadr[j] for j in ids]), np.array([m.jnt_dofadr[j] for j in ids])


def arm_pad_mass(model, variant: str) -> float:
    """Point mass MuJoCo hangs on the arm tip: none in ``pads`` (pads ride on the object)."""
    return model.contact["pad_mass"] if variant == "contact" else 0.0


def compiled_parameter_error(model, m: mujoco.MjModel) -> float:
    """Max |compiled - JSON| over link masses, COM offsets, inertias, lengths and the object."""
    errs = []
    for i, arm in enumerate(model.arms, start=1):
        for k in range(arm.n):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"arm{i}_link{k + 1}")
            errs.append(abs(m.body_mass[b] - arm.masses[k]))
            errs.append(abs(m.body_inertia[b][2] - arm.inertias[k]))
            errs.append(abs(m.body_ipos[b][0] - arm.lengths[k] / 2))
            if k + 1 < arm.n:
                child = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"arm{i}_link{k + 2}")
                errs.append(abs(m.body_pos[child][0] - arm.lengths[k]))
            else:
                s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"arm{i}_tip")
                errs.append(abs(m.site_pos[s][0] - arm.lengths[k]))
        b1 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"arm{i}_link1")
        errs.append(float(np.max(np.abs(m.body_pos[b1][:2] - np.array(arm.base)))))
    ob = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    errs.append(abs(m.body_mass[ob] - model.object.mass))
    errs.append(abs(m.body_inertia[ob][2] - model.object.inertia))
    return float(max(errs))


def static_check(model, variant: str = "pads", n_states: int = 1000, seed: int = 0) -> StaticResult:
    """Run the L1 comparison on ``n_states`` random states per arm (q in [-pi, pi],
    q_dot in [-3, 3] rad/s), other joints at the keyframe ``grasp`` and at rest."""
    m = mujoco.MjModel.from_xml_string(mjcf.build(model, variant))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    pad = arm_pad_mass(model, variant)
    out: dict[str, float] = {}
    full_m = np.zeros((m.nv, m.nv))
    jacp = np.zeros((3, m.nv))
    jacr = np.zeros((3, m.nv))
    for i, arm in enumerate(model.arms, start=1):
        qadr, vadr = joint_indices(m, i, arm.n)
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"arm{i}_tip")
        body = m.site_bodyid[site]
        err = dict.fromkeys(QUANTITIES, 0.0)
        for _ in range(n_states):
            mujoco.mj_resetDataKeyframe(m, d, 0)
            q = rng.uniform(-np.pi, np.pi, arm.n)
            qd = rng.uniform(-3.0, 3.0, arm.n)
            d.qpos[qadr] = q
            d.qvel[:] = 0.0
            d.qvel[vadr] = qd
            mujoco.mj_forward(m, d)
            err["tip"] = max(err["tip"], np.max(np.abs(d.site_xpos[site][:2] - arm.tip(q)[:2])))
            mujoco.mj_jacSite(m, d, jacp, jacr, site)
            err["J"] = max(err["J"], np.max(np.abs(jacp[:2, vadr] - arm.jacobian(q))))
            mujoco.mj_jacDot(m, d, jacp, jacr, d.site_xpos[site], body)
            jdqd = jacp[:2] @ d.qvel
            err["Jdot_qdot"] = max(err["Jdot_qdot"], np.max(np.abs(jdqd - arm.jdot_qdot(q, qd))))
            mujoco.mj_fullM(m, d, full_m)
            mm = full_m[np.ix_(vadr, vadr)]
            err["M"] = max(err["M"], np.max(np.abs(mm - arm.mass_matrix(q, pad))))
            err["h"] = max(err["h"], np.max(np.abs(d.qfrc_bias[vadr] - arm.bias(q, qd, pad))))
        for k, v in err.items():
            out[f"arm{i}.{k}"] = float(v)
    out.update(object_check(model, m, d, rng, n_states))
    return StaticResult(variant, n_states, out, compiled_parameter_error(model, m))


def object_check(model, m, d, rng, n_states: int) -> dict[str, float]:
    """``W F`` (Rust) against the object's generalised force from ``mj_applyFT`` of each
    contact force at its contact point, and ``B V_I`` producing none, on random object poses
    and forces (N, N m)."""
    obj = model.object
    jx = [
        m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]
        for n in ("object_x", "object_y", "object_th")
    ]
    qx = [
        m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]
        for n in ("object_x", "object_y", "object_th")
    ]
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    qfrc = np.zeros(m.nv)
    err_w = err_b = 0.0
    for _ in range(n_states):
        mujoco.mj_resetDataKeyframe(m, d, 0)
        phi = np.array([rng.uniform(-0.3, 0.3), rng.uniform(0.0, 0.6), rng.uniform(-np.pi, np.pi)])
        d.qpos[qx] = phi
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        pts = obj.contact_points(phi)
        f = rng.uniform(-10.0, 10.0, 4)
        for forces, err_kind in (
            (f, "W"),
            (obj.internal_basis(phi[2]) @ rng.uniform(-10, 10, 1), "WB"),
        ):
            qfrc[:] = 0.0
            for i in range(2):
                force = np.array([forces[2 * i], forces[2 * i + 1], 0.0])
                point = np.array([pts[i, 0], pts[i, 1], 0.0])
                mujoco.mj_applyFT(m, d, force, np.zeros(3), point, body, qfrc)
            if err_kind == "W":
                err_w = max(err_w, float(np.max(np.abs(qfrc[jx] - obj.grasp_matrix(phi[2]) @ f))))
            else:
                err_b = max(err_b, float(np.max(np.abs(qfrc[jx]))))
    return {"object.W": err_w, "object.WB": err_b}
