"""Level L1: static cross-check of the Rust model against what the compiled MuJoCo model does.

On random joint states of each arm, compares tip position (``site_xpos``; arm lengths and base
pose), the tip Jacobian (``mj_jacSite``), ``J_dot q_dot`` (``mj_jacDot``), the joint-space
inertia (``mj_fullM``; masses, inertias, COM offsets) and the bias forces (``qfrc_bias``) with
the Rust arm. For the object: ``W F`` and ``W B V_I`` against ``mj_applyFT`` at the contact
points; the object's inertia block of ``mj_fullM`` (mass, inertia and the pads it carries)
against ``m_o + 2 m_pad``, ``I_o + 2 m_pad a^2``; in ``pads``, the pad sites against the Rust
contact points (``half_length``), each pad's own inertia (``pad_mass``) and the spring-damper
force of its slide for random displacements and rates (``qfrc_passive`` against
``K_stiff delta + D_stiff delta_dot``, eq. 13); the object box (``size``) where the model has
one. Finally the compiled attributes against the JSON. World frame, SI units. Works on the
generated MJCF or the user's own (``mjcf_file``), found by the documented names.
"""

from __future__ import annotations

from os import PathLike
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dualarm._core import Model

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from dualarm.gate.checks import nan_max
from dualarm.reference import mjcf
from dualarm.reference.elements import Elements
from dualarm.reference.mujoco_plant import load_mjcf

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
    suspects: list[Any]  # parameter_suspects of the compiled model


def arm_pad_mass(model: Model, variant: str) -> float:
    """Point mass MuJoCo hangs on the arm tip: none in ``pads`` (pads ride on the object)."""
    return model.contact["pad_mass"] if variant == "contact" else 0.0


def compiled_parameters(
    model: Model, m: mujoco.MjModel, el: Elements
) -> list[tuple[str, float, float, str]]:
    """``(parameter, MuJoCo value, model value, unit)`` for every number of the model file
    the compiled MuJoCo model holds: link masses, inertias, COM offsets, lengths, base
    positions and angles, the object's mass and inertia (bodies found through their joints);
    in ``pads`` each pad's spring stiffness and damping, mass, distance from the object's
    centre and keyframe penetration."""
    rows = []
    for i, arm in enumerate(model.arms, start=1):
        bodies = [m.jnt_bodyid[j] for j in el.arm_joints[i - 1]]
        for k in range(arm.n):
            b, link = bodies[k], f"arm {i} link {k + 1}"
            rows.append((f"{link} mass", m.body_mass[b], arm.masses[k], "kg"))
            rows.append((f"{link} inertia", m.body_inertia[b][2], arm.inertias[k], "kg m^2"))
            rows.append((f"{link} COM offset", m.body_ipos[b][0], arm.lengths[k] / 2, "m"))
            rows.append(
                (f"{link} lateral COM", float(np.max(np.abs(m.body_ipos[b][1:]))), 0.0, "m")
            )
            if k + 1 < arm.n:
                nxt = m.body_pos[bodies[k + 1]][0]
            else:
                nxt = m.site_pos[el.tip_sites[i - 1]][0]
            rows.append((f"{link} length", nxt, arm.lengths[k], "m"))
        for k, axis in enumerate("xy"):
            rows.append((f"arm {i} base {axis}", m.body_pos[bodies[0]][k], arm.base[k], "m"))
        q = m.body_quat[bodies[0]]
        rows.append((f"arm {i} base angle", 2 * math.atan2(q[3], q[0]), arm.base_angle, "rad"))
    ob = el.object_body
    rows.append(("object mass", m.body_mass[ob], model.object.mass, "kg"))
    rows.append(("object inertia", m.body_inertia[ob][2], model.object.inertia, "kg m^2"))
    if el.variant == "pads":
        c = model.contact
        a = model.object.half_length
        for i, (at, _) in enumerate(model.object.sites, start=1):
            j = el.pad_slides[i - 1]
            b = m.jnt_bodyid[j]
            rows.append((f"pad {i} K_stiff", m.jnt_stiffness[j], c["K_stiff"], "N/m"))
            rows.append((f"pad {i} D_stiff", m.dof_damping[m.jnt_dofadr[j]], c["D_stiff"], "N s/m"))
            rows.append((f"pad {i} mass", m.body_mass[b], c["pad_mass"], "kg"))
            if at[1] == 0.0 and abs(at[0]) == a:  # an end face: the pair's distance a
                rows.append((f"pad {i} half_length", abs(m.body_pos[b][0]), a, "m"))
            else:
                rows.append((f"pad {i} site x", m.body_pos[b][0], at[0], "m"))
                rows.append((f"pad {i} site y", m.body_pos[b][1], at[1], "m"))
            rows.append(
                (
                    f"pad {i} delta_0",
                    m.key_qpos[el.key][m.jnt_qposadr[j]],
                    model.grasp["delta_0"],
                    "m",
                )
            )
            if model.object.rigid:
                for jj, ks, ds, ku, du in (
                    (el.pad_springs[2 * i - 2], "K_shear", "D_shear", "N/m", "N s/m"),
                    (el.pad_springs[2 * i - 1], "K_rot", "D_rot", "N m/rad", "N m s/rad"),
                ):
                    rows.append((f"pad {i} {ks}", m.jnt_stiffness[jj], c[ks], ku))
                    rows.append((f"pad {i} {ds}", m.dof_damping[m.jnt_dofadr[jj]], c[ds], du))
                rows.append(
                    (f"pad {i} pad_inertia", m.body_inertia[b][2], c["pad_inertia"], "kg m^2")
                )
    return [(n, float(a), float(b), u) for n, a, b, u in rows]


def parameter_suspects(
    rows: list[tuple[str, float, float, str]], tol: float = 1e-12
) -> list[dict[str, Any]]:
    """The compiled parameters that differ from the model file, largest relative difference
    first: ``{parameter, mujoco, model, unit, relative}``."""
    out = []
    for name, mj, js, unit in rows:
        if abs(mj - js) > tol:
            rel = (mj - js) / abs(js) if js != 0 else float("inf")
            out.append(
                {"parameter": name, "mujoco": mj, "model": js, "unit": unit, "relative": rel}
            )
    # a COM offset is derived from the length (uniform bars): on a tie the length explains it
    return sorted(out, key=lambda r: (-round(abs(r["relative"]), 12), "COM" in r["parameter"]))


def static_check(
    model: Model,
    variant: str = "pads",
    n_states: int = 1000,
    seed: int = 0,
    mjcf_file: str | PathLike[str] | None = None,
    mujoco_model: Model | None = None,
) -> StaticResult:
    """Run the L1 comparison on ``n_states`` random states per arm (q in [-pi, pi],
    q_dot in [-3, 3] rad/s), other joints at the keyframe ``grasp`` and at rest. The MuJoCo
    side is ``mjcf_file``, or generated from ``mujoco_model`` (default: ``model``)."""
    if mjcf_file is not None:
        m, where = load_mjcf(mjcf_file), str(mjcf_file)
    else:
        m = mjcf.compile_model(mujoco_model or model, variant)[0]
        where = f"generated MJCF ({variant})"
    el = Elements.of(m, model, variant, where)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    pad = arm_pad_mass(model, variant)
    out: dict[str, float] = {}
    full_m = np.zeros((m.nv, m.nv))
    jacp = np.zeros((3, m.nv))
    jacr = np.zeros((3, m.nv))
    rigid = model.object.rigid
    rows_j = model.object.task_dim
    for i, arm in enumerate(model.arms, start=1):
        qadr, vadr = el.arm_qadr(i - 1), el.arm_vadr(i - 1)
        site = el.tip_sites[i - 1]
        body = m.site_bodyid[site]
        err = dict.fromkeys(QUANTITIES + (("tip_angle",) if rigid else ()), 0.0)
        for _ in range(n_states):
            mujoco.mj_resetDataKeyframe(m, d, 0)
            q = rng.uniform(-np.pi, np.pi, arm.n)
            qd = rng.uniform(-3.0, 3.0, arm.n)
            d.qpos[qadr] = q
            d.qvel[:] = 0.0
            d.qvel[vadr] = qd
            mujoco.mj_forward(m, d)
            err["tip"] = nan_max(err["tip"], np.max(np.abs(d.site_xpos[site][:2] - arm.tip(q)[:2])))
            if rigid:  # the hand's angle: the site's x axis in the world
                xm = d.site_xmat[site]
                ang = math.atan2(xm[3], xm[0]) - arm.tip(q)[2]
                ang = abs(math.atan2(math.sin(ang), math.cos(ang)))
                err["tip_angle"] = nan_max(err["tip_angle"], ang)
            mujoco.mj_jacSite(m, d, jacp, jacr, site)
            jm = np.vstack([jacp[:2, vadr], jacr[2:3, vadr]]) if rigid else jacp[:2, vadr]
            err["J"] = nan_max(err["J"], np.max(np.abs(jm - arm.jacobian(q, rows_j))))
            mujoco.mj_jacDot(m, d, jacp, jacr, d.site_xpos[site], body)
            jdqd = jacp[:2] @ d.qvel
            err["Jdot_qdot"] = nan_max(
                err["Jdot_qdot"], np.max(np.abs(jdqd - arm.jdot_qdot(q, qd)))
            )
            mujoco.mj_fullM(m, d, full_m)
            mm = full_m[np.ix_(vadr, vadr)]
            err["M"] = nan_max(err["M"], np.max(np.abs(mm - arm.mass_matrix(q, pad))))
            err["h"] = nan_max(err["h"], np.max(np.abs(d.qfrc_bias[vadr] - arm.bias(q, qd, pad))))
        for k, v in err.items():
            out[f"arm{i}.{k}"] = float(v)
    out.update(object_check(model, m, d, el, rng, n_states))
    out.update(object_inertia_check(model, m, d, el))
    if variant == "pads":
        out.update(pad_check(model, m, d, el, rng, n_states))
    out.update(box_check(model, m, el))
    rows = compiled_parameters(model, m, el)
    return StaticResult(
        variant,
        n_states,
        out,
        nan_max(*(abs(a - b) for _, a, b, _ in rows)),
        parameter_suspects(rows),
    )


def object_check(
    model: Model,
    m: mujoco.MjModel,
    d: mujoco.MjData,
    el: Elements,
    rng: np.random.Generator,
    n_states: int,
) -> dict[str, float]:
    """``W F`` (Rust) against the object's generalised force from ``mj_applyFT`` of each
    contact force at its contact point, and ``B V_I`` producing none, on random object poses
    and forces (N, N m)."""
    obj = model.object
    jx, qx = el.object_vadr(), el.object_qadr()
    body = el.object_body
    qfrc = np.zeros(m.nv)
    err_w = err_b = 0.0
    for _ in range(n_states):
        mujoco.mj_resetDataKeyframe(m, d, 0)
        phi = np.array([rng.uniform(-0.3, 0.3), rng.uniform(0.0, 0.6), rng.uniform(-np.pi, np.pi)])
        d.qpos[qx] = phi
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        pts = obj.contact_points(phi)
        w = obj.task_dim  # rigid: force and moment per contact
        nb = obj.n_internal
        nh = len(model.arms)
        f = rng.uniform(-10.0, 10.0, nh * w)
        for forces, err_kind in (
            (f, "W"),
            (obj.internal_basis(phi[2]) @ rng.uniform(-10, 10, nb), "WB"),
        ):
            qfrc[:] = 0.0
            for i in range(nh):
                force = np.array([forces[w * i], forces[w * i + 1], 0.0])
                torque = np.array([0.0, 0.0, forces[w * i + 2] if w == 3 else 0.0])
                point = np.array([pts[i, 0], pts[i, 1], 0.0])
                mujoco.mj_applyFT(m, d, force, torque, point, body, qfrc)
            if err_kind == "W":
                err_w = max(err_w, float(np.max(np.abs(qfrc[jx] - obj.grasp_matrix(phi[2]) @ f))))
            else:
                err_b = max(err_b, float(np.max(np.abs(qfrc[jx]))))
    return {"object.W": err_w, "object.WB": err_b}


def object_inertia_check(
    model: Model, m: mujoco.MjModel, d: mujoco.MjData, el: Elements
) -> dict[str, float]:
    """The object's 3x3 block of ``mj_fullM`` (pads at their springs' rest) against the Rust
    model's object with the pad masses it carries in ``pads``: ``diag(m_o + n m_pad,
    m_o + n m_pad, I_o + m_pad sum |d_i|^2 + n I_pad)`` (kg, kg m^2; two arms at the end faces:
    ``I_o + 2 m_pad a^2``) and the coupling ``-m_pad sum r_y``, ``m_pad sum r_x`` of the pads'
    world offsets ``r_i``."""
    jx = el.object_vadr()
    variant = el.variant
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.qpos[el.pad_q] = 0.0  # pads at their springs' rest (none in contact)
    d.qpos[el.spring_q] = 0.0
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    obj, c = model.object, model.contact
    mp = c["pad_mass"] if variant == "pads" else 0.0
    ip = c["pad_inertia"] if variant == "pads" and obj.rigid else 0.0
    nh = len(model.arms)
    r2 = sum(at[0] * at[0] + at[1] * at[1] for at, _ in obj.sites)
    want = np.diag([obj.mass + nh * mp, obj.mass + nh * mp, obj.inertia + mp * r2 + nh * ip])
    # the pads' coupling of translation and turn at the keyframe's angle: -m_pad sum r_y,
    # m_pad sum r_x (0 for two end faces: their offsets cancel)
    r = obj.contact_points([0.0, 0.0, float(d.qpos[el.object_qadr()[2]])])
    want[0, 2] = want[2, 0] = -mp * float(np.sum(r[:, 1]))
    want[1, 2] = want[2, 1] = mp * float(np.sum(r[:, 0]))
    return {"object.M": float(np.max(np.abs(full[np.ix_(jx, jx)] - want)))}


def pad_check(
    model: Model,
    m: mujoco.MjModel,
    d: mujoco.MjData,
    el: Elements,
    rng: np.random.Generator,
    n_states: int,
) -> dict[str, float]:
    """Pads: site positions against the Rust contact points at random object poses (pads at
    rest; m), each pad's own inertia against ``pad_mass`` (kg), and the slide's passive force
    against ``-(K_stiff delta + D_stiff delta_dot)`` for random ``delta``, ``delta_dot`` (N)."""
    qx = el.object_qadr()
    pq, pv, sites = el.pad_q, el.pad_v, el.pad_sites
    rigid = model.object.rigid
    rq, rv = el.spring_q, el.spring_v
    c = model.contact
    full = np.zeros((m.nv, m.nv))
    err_p = err_k = err_m = err_r = 0.0
    for _ in range(n_states):
        mujoco.mj_resetDataKeyframe(m, d, 0)
        phi = np.array([rng.uniform(-0.3, 0.3), rng.uniform(0.0, 0.6), rng.uniform(-np.pi, np.pi)])
        d.qpos[qx] = phi
        d.qpos[pq] = 0.0
        if rigid:
            d.qpos[rq] = 0.0
        d.qvel[:] = 0.0
        mujoco.mj_kinematics(m, d)
        pts = model.object.contact_points(phi)
        nh = len(sites)
        for i in range(nh):
            err_p = max(err_p, float(np.max(np.abs(d.site_xpos[sites[i]][:2] - pts[i]))))
        delta = rng.uniform(-2e-3, 2e-3, nh)
        rate = rng.uniform(-0.1, 0.1, nh)
        d.qpos[pq] = delta
        d.qvel[pv] = rate
        mujoco.mj_forward(m, d)
        want = -(c["K_stiff"] * delta + c["D_stiff"] * rate)
        err_k = max(err_k, float(np.max(np.abs(d.qfrc_passive[pv] - want))))
        if rigid:  # shear (m) and rotation (rad) springs of each pad
            dis = rng.uniform(-2e-3, 2e-3, 2 * nh)
            rr = rng.uniform(-0.1, 0.1, 2 * nh)
            d.qpos[rq] = dis
            d.qvel[rv] = rr
            mujoco.mj_forward(m, d)
            k = np.array([c["K_shear"], c["K_rot"]] * nh)
            dd = np.array([c["D_shear"], c["D_rot"]] * nh)
            err_r = max(err_r, float(np.max(np.abs(d.qfrc_passive[rv] + k * dis + dd * rr))))
        mujoco.mj_fullM(m, d, full)
        err_m = max(err_m, float(np.max(np.abs(np.diag(full)[pv] - c["pad_mass"]))))
    out = {"pads.points": err_p, "pads.spring": err_k, "pads.mass": err_m}
    if rigid:
        out["pads.rigid_springs"] = err_r
    return out


def box_check(model: Model, m: mujoco.MjModel, el: Elements) -> dict[str, float]:
    """The object box ``object_geom`` half-sizes against ``size / 2`` (m), when the model has
    one (the contact variant needs it: the fingers touch its faces, :class:`Elements`)."""
    g = el.object_geom
    if g < 0:
        return {}
    w, h = model.object.size
    return {"object.size": float(np.max(np.abs(m.geom_size[g][:2] - np.array([w / 2, h / 2]))))}
