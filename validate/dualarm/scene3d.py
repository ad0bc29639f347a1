"""Two real arms holding one object in 3-D, on both plants: the Rust reference plant
(:class:`dualarm._core.SpatialPlant`) and the MuJoCo model of the same scene built from the
users' arm files as they are (``mujoco.MjSpec``: each file attached at its base pose).

The grasp is the core's model exactly (``dualarm_core::spatial_plant``): under each hand a
pad body with three sprung slides along the hand's axes and a sprung ball joint (no ball
spring for a point grasp), welded to the free object by a stiff weld. The MuJoCo model of this
*reference* variant leaves out what the Rust plant does not model, and says so: contacts are
off, joint limits off (the runs stay inside the ranges at the start; a limit is a constraint,
not smooth dynamics), every arm joint's friction loss set to 0; the arms' own armature and
damping stay. The difference between the plants is then the weld's softness (it falls as the
weld stiffens) and round-off: the floor a budget is derived from.

Not built yet: the scene file, the controllers in 3-D, the contact variant, the levels and the
reports (the spatial cooperation issue).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Weld time constant (s) and damping ratio of the pad-object welds: stiff (the planar rigid
#: grasp's 0.25 ms).
WELD_SOLREF = (0.00025, 1.0)
#: Its impedance: as hard as MuJoCo allows (the planar pads' connects use the same).
WELD_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)


@dataclass
class Scene3:
    """A scene's values (world frame, SI): per arm its file, hand (site or body), base pose;
    the object's mass, inertia about its centre of mass (object frame) and initial pose; per
    hand the pad (pose in the object frame, mass, inertia about its origin) and compliance
    ``(k_lin, d_lin, k_rot, d_rot)``; the grasp ``"rigid"`` or ``"point"``; the initial
    joint angles."""

    files: tuple
    hands: tuple
    base_pos: tuple
    base_quat: tuple
    mass: float
    inertia: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    pad_pos: tuple
    pad_rot: tuple
    pad_mass: tuple
    pad_inertia: tuple
    compliance: tuple
    grasp: str
    q: tuple
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))


def arms_of(scene: Scene3):
    """The two Rust arms (:func:`dualarm.arms.load_arm` at the base poses)."""
    from dualarm.arms import load_arm

    return [
        load_arm(f, h, base_pos=p, base_quat=q)
        for f, h, p, q in zip(
            scene.files, scene.hands, scene.base_pos, scene.base_quat, strict=True
        )
    ]


def grasp_at(files, hands, base_pos, base_quat, q, mass, inertia, grasp, compliance,
             pad_mass=0.05, pad_inertia=2e-5, att=(1.0, 0.0, 0.0, 0.0)) -> Scene3:  # fmt: skip
    """A scene whose object sits between the hands at joint angles ``q`` (its centre midway,
    attitude ``att``), each pad on its hand: the springs at rest."""
    import mujoco

    from dualarm.arms import load_arm

    arms = [
        load_arm(f, h, base_pos=p, base_quat=b)
        for f, h, p, b in zip(files, hands, base_pos, base_quat, strict=True)
    ]
    poses = [a.hand(qq) for a, qq in zip(arms, q, strict=True)]
    centre = (poses[0][0] + poses[1][0]) / 2
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, np.asarray(att, float))
    r = r.reshape(3, 3)
    return Scene3(
        files=tuple(files),
        hands=tuple(hands),
        base_pos=tuple(base_pos),
        base_quat=tuple(base_quat),
        mass=mass,
        inertia=np.asarray(inertia, float),
        pos=centre,
        quat=np.asarray(att, float),
        pad_pos=tuple(r.T @ (p - centre) for p, _ in poses),
        pad_rot=tuple(r.T @ rot for _, rot in poses),
        pad_mass=(pad_mass, pad_mass),
        pad_inertia=(np.eye(3) * pad_inertia, np.eye(3) * pad_inertia),
        compliance=tuple(compliance),
        grasp=grasp,
        q=tuple(np.asarray(x, float) for x in q),
    )


def rust_plant(scene: Scene3):
    """The Rust reference plant of ``scene`` at its initial state."""
    from dualarm import _core

    arms = arms_of(scene)
    return _core.SpatialPlant(
        arms=(arms[0]._core, arms[1]._core),
        mass=scene.mass,
        inertia=scene.inertia.tolist(),
        grasp=scene.grasp,
        pad_pos=[list(map(float, p)) for p in scene.pad_pos],
        pad_rot=[np.asarray(r).tolist() for r in scene.pad_rot],
        pad_mass=list(scene.pad_mass),
        pad_inertia=[np.asarray(i).tolist() for i in scene.pad_inertia],
        compliance=[list(c) for c in scene.compliance],
        gravity=list(map(float, scene.gravity)),
        q=[list(map(float, x)) for x in scene.q],
        qd=[[0.0] * len(x) for x in scene.q],
        pos=list(map(float, scene.pos)),
        quat=list(map(float, scene.quat)),
        twist=[0.0] * 6,
    )


def _mat2quat(r) -> np.ndarray:
    import mujoco

    out = np.zeros(4)
    mujoco.mju_mat2Quat(out, np.asarray(r, float).ravel())
    return out


def mujoco_model(scene: Scene3, dt: float, weld_solref=WELD_SOLREF):
    """The MuJoCo reference model of ``scene`` (module doc): ``(MjModel, MjData, names)``
    with the data at the scene's initial state; ``names`` holds the arm joints' qpos and dof
    addresses per arm and the object's free joint address."""
    import mujoco

    from dualarm.arms import compile_model

    spec = mujoco.MjSpec()
    spec.option.timestep = dt
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.gravity = np.asarray(scene.gravity, float)
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    arms = arms_of(scene)
    pads = []
    for i, (f, hand) in enumerate(zip(scene.files, scene.hands, strict=True)):
        child = mujoco.MjSpec.from_file(str(f))
        for j in child.joints:
            j.frictionloss = 0.0
        frame = spec.worldbody.add_frame(
            pos=np.asarray(scene.base_pos[i], float), quat=np.asarray(scene.base_quat[i], float)
        )
        frame.attach_body(child.worldbody.first_body(), f"a{i}/", "")
        m_arm = compile_model(f)
        if arms[i].hand_kind == "site":
            sid = mujoco.mj_name2id(m_arm, mujoco.mjtObj.mjOBJ_SITE, hand)
            body = mujoco.mj_id2name(m_arm, mujoco.mjtObj.mjOBJ_BODY, int(m_arm.site_bodyid[sid]))
            pos, quat = m_arm.site_pos[sid].copy(), m_arm.site_quat[sid].copy()
        else:
            body, pos, quat = hand, np.zeros(3), np.array([1.0, 0, 0, 0])
        parent = spec.body(f"a{i}/{body}")
        pad = parent.add_body(name=f"pad{i}", pos=pos, quat=quat)
        # MjSpec's add_body(pos=...) leaves the inertial frame at that same offset: the pad's
        # centre of mass is its origin
        pad.ipos, pad.iquat = np.zeros(3), np.array([1.0, 0, 0, 0])
        pad.mass = float(scene.pad_mass[i])
        pad.fullinertia = _full(np.asarray(scene.pad_inertia[i], float))
        pad.explicitinertial = True
        k_lin, d_lin, k_rot, d_rot = scene.compliance[i]
        for a, axis in enumerate(np.eye(3)):
            pad.add_joint(name=f"pad{i}_s{a}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis,
                          stiffness=[k_lin, 0, 0], damping=[d_lin, 0, 0])  # fmt: skip
        pad.add_joint(name=f"pad{i}_ball", type=mujoco.mjtJoint.mjJNT_BALL,
                      stiffness=[k_rot, 0, 0], damping=[d_rot, 0, 0])  # fmt: skip
        pads.append(pad)
    obj = spec.worldbody.add_body(name="object", pos=np.asarray(scene.pos, float),
                                  quat=np.asarray(scene.quat, float))  # fmt: skip
    obj.add_freejoint(name="object_free")
    obj.ipos, obj.iquat = np.zeros(3), np.array([1.0, 0, 0, 0])  # (as for the pads)
    obj.mass = float(scene.mass)
    obj.fullinertia = _full(scene.inertia)
    obj.explicitinertial = True
    for i in range(2):
        rel = np.r_[np.zeros(3), scene.pad_pos[i], _mat2quat(scene.pad_rot[i]), 1.0, 0.0]
        spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                          name1="object", name2=f"pad{i}", data=rel,
                          solref=list(weld_solref), solimp=list(WELD_SOLIMP))  # fmt: skip
    m = spec.compile()
    d = mujoco.MjData(m)
    names = {"qpos": [], "dof": []}
    for i, arm in enumerate(arms):
        jid = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"a{i}/{n}") for n in arm.joint_names
        ]
        names["qpos"].append([int(m.jnt_qposadr[j]) for j in jid])
        names["dof"].append([int(m.jnt_dofadr[j]) for j in jid])
        d.qpos[names["qpos"][i]] = scene.q[i]
    free = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object_free")
    names["free"] = int(m.jnt_qposadr[free])
    names["free_dof"] = int(m.jnt_dofadr[free])
    d.qpos[names["free"] : names["free"] + 3] = scene.pos
    d.qpos[names["free"] + 3 : names["free"] + 7] = scene.quat
    mujoco.mj_forward(m, d)
    return m, d, names


def _full(i: np.ndarray) -> list:
    """MuJoCo's ``fullinertia`` order: xx, yy, zz, xy, xz, yz."""
    return [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]]
