"""Suspects of a scene: which parameter of the scene, changed alone, best explains the
difference between the Rust plant and MuJoCo at L2 (both free under gravity from the scene's
initial state, :mod:`dualarm.spatial.scene_check`).

The parameters (:func:`parameters`) are every number the Rust side reads: per arm each body's
mass, centre of mass, principal inertias and offset, each joint's armature and damping (the
arm-file parameters of ``compare-arms``, named ``arm<i> <name>``); per hand the grasp's
stiffnesses and dampings and the pad's mass; the object's mass and principal inertias. Each
one's sensitivity is the change of the Rust L2 run when it moves by ``STEP`` of its scale
(finite difference, one Rust run each: about 10 ms); the difference of the runs, per signal in
units of its L2 budget, is then fitted by each sensitivity alone
(:func:`dualarm.gate.localize.rank`)
and the best fits are the suspects, with the value each implies for MuJoCo's model.

:func:`plant` makes the same changes on MuJoCo's side (the compiled model edited, or the scene
rebuilt): the planted errors of ``dualarm scene-sensitivity``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import mujoco

    from dualarm.spatial.scene3d import Scene3

import numpy as np

from dualarm.gate.localize import STEP, Param, rank

#: Suspects whose explained share is within this of the best are reported as tied.
TIE = 1e-6


def _arm_parts(scene: Scene3) -> list[Any]:
    """Per arm its core parameters, hand kind and info (:func:`dualarm.spatial.arms.arm_params`)."""
    from dualarm.spatial.arms import arm_params, shared_model

    return [
        arm_params(shared_model(f), h, str(f), p, q)
        for f, h, p, q in zip(
            scene.files, scene.hands, scene.base_pos, scene.base_quat, strict=True
        )
    ]


def owners(scene: Scene3, parts: list[Any] | None = None) -> list[dict[str, int]]:
    """Per arm, for each body its file gives, the arm whose Rust copy of it is the one that
    moves: itself, but in a robot of several arms (:func:`dualarm.spatial.scene3d.robots`,
    one MuJoCo body for all their copies) the arm whose chain carries the body, or for the
    trunk (carried by none) the robot's first arm. Each body is then one parameter, planted
    and changed once."""
    from dualarm.spatial.scene3d import arms_of, robots

    parts = _arm_parts(scene) if parts is None else parts
    arms = arms_of(scene)
    robot = robots(scene, arms)
    moved = []
    for (params, _, _), arm in zip(parts, arms, strict=True):
        parent = params["body_parent"]
        root = params["joint_body"][params["joint_names"].index(arm.joint_names[0])]

        def carried(b: int, parent: list[int] = parent, root: int = root) -> bool:
            while b >= 0 and b != root:
                b = parent[b]
            return b == root

        moved.append({n for b, n in enumerate(params["body_names"]) if carried(b)})
    out = []
    for a, (params, _, _) in enumerate(parts):
        group = [b for b in range(len(parts)) if robot[b] == robot[a]]
        own = {}
        for n in params["body_names"]:
            movers = [b for b in group if n in moved[b]]
            own[n] = movers[0] if movers else group[0]
        out.append(own)
    return out


def parameters(scene: Scene3) -> list[tuple[Param, Callable[..., Any]]]:
    """``(Param, change)`` for every parameter of the module doc; ``change(delta)`` returns the
    Rust side ``(scene, arms)`` with that parameter moved by ``delta`` (its unit). A body of a
    robot of several arms (:func:`owners`) is one parameter, named by its owner, that moves
    every arm's copy of it, as its one MuJoCo body does."""
    from dualarm.spatial.arms import build
    from dualarm.spatial.compare_arms import _set
    from dualarm.spatial.compare_arms import parameters as arm_parameters

    parts = _arm_parts(scene)
    arms = [build(p, h, k, i) for (p, k, i), h in zip(parts, scene.hands, strict=True)]
    own = owners(scene, parts)
    out: list[tuple[Param, Callable[..., Any]]] = []
    for a, (params, _, _) in enumerate(parts):
        for prm, where in arm_parameters(params):
            body = params["body_names"][where[1]] if where[0].startswith("body_") else None
            if body is not None and own[a][body] != a:
                continue  # another arm's copy of this body is the one that moves
            # every arm holding a copy of the body (itself alone unless it shares a robot)
            copies = [
                (b, (where[0], parts[b][0]["body_names"].index(body), *where[2:]))
                for b in range(len(parts))
                if body is not None
                and b != a
                and own[b].get(body) == a
                and body in parts[b][0]["body_names"]
            ]

            def change_arm(
                delta: float,
                a: int = a,
                where: tuple[Any, ...] = where,
                copies: list[Any] = copies,
            ) -> tuple[Scene3, list[Any]]:
                moved = list(arms)
                for b, w in [(a, where), *copies]:
                    params, kind, info = parts[b]
                    moved[b] = build(_set(params, w, delta), scene.hands[b], kind, info)
                return scene, moved

            out.append((dataclasses.replace(prm, label=f"arm{a} {prm.label}"), change_arm))
    units = ("N/m", "N s/m", "N m/rad", "N m s/rad")
    for i in range(len(scene.files)):
        for k, key in enumerate(("k_lin", "d_lin", "k_rot", "d_rot")):
            v = float(scene.compliance[i][k])
            if not scene.grasp.has_moment and k >= 2:
                continue  # a point grasp has no rotational spring

            def change_spring(delta: float, i: int = i, k: int = k) -> tuple[Scene3, list[Any]]:
                comp = [list(c) for c in scene.compliance]
                comp[i][k] += delta
                return dataclasses.replace(scene, compliance=tuple(comp)), arms

            out.append((Param(f"hand{i} {key}", (), v, units[k], max(abs(v), 1e-3)), change_spring))
        m = float(scene.pad_mass[i])

        def pad(delta: float, i: int = i) -> tuple[Scene3, list[Any]]:
            pm = list(scene.pad_mass)
            pm[i] += delta
            return dataclasses.replace(scene, pad_mass=tuple(pm)), arms

        out.append((Param(f"pad{i} mass", (), m, "kg", max(m, 1e-3)), pad))

    def mass(delta: float) -> tuple[Scene3, list[Any]]:
        return dataclasses.replace(scene, mass=scene.mass + delta), arms

    out.append((Param("object mass", (), scene.mass, "kg", scene.mass), mass))
    for k in range(3):
        v = float(scene.inertia[k, k])

        def inertia(delta: float, k: int = k) -> tuple[Scene3, list[Any]]:
            i = scene.inertia.copy()
            i[k, k] += delta
            return dataclasses.replace(scene, inertia=i), arms

        out.append((Param(f"object inertia {'xyz'[k]}", (), v, "kg m^2", max(v, 1e-4)), inertia))
    return out


def rotvec(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """The rotation vector of ``qa qb^-1`` (rad, world), for small rotations."""
    w = qa[0] * qb[0] + qa[1:] @ qb[1:]
    v = qb[0] * qa[1:] - qa[0] * qb[1:] - np.cross(qa[1:], qb[1:])
    result: np.ndarray = 2.0 * v * np.sign(w if w != 0 else 1.0)
    return result


def vector(a: list[Any], b: list[Any], budgets: dict[str, Any]) -> np.ndarray:
    """``(b - a) / budget`` of every L2 signal over the samples, flattened."""
    parts = []
    for (qa, pa, oa), (qb, pb, ob) in zip(a, b, strict=True):
        parts += [
            (qb - qa) / budgets["joints"],
            (pb - pa) / budgets["object position"],
            rotvec(ob, oa) / budgets["object angle"],
        ]
    return np.concatenate(parts)


class SceneSuspects:
    """The suspects of a scene at L2: its nominal Rust run and every parameter's sensitivity,
    computed once (``duration``: the L2 run's, s); :meth:`explain` ranks them for a MuJoCo run."""

    def __init__(self, scene: Scene3, duration: float, budgets: dict[str, Any]) -> None:
        from dualarm.spatial.scene_check import DT, initial_motion, rust_run

        self.budgets = dict(budgets)
        self.motion = initial_motion(scene)  # the same start for every rerun
        self.nominal = rust_run(scene, DT, duration, motion=self.motion)
        self.params, self.cols = [], {}
        for prm, change in parameters(scene):
            sc, arms = change(STEP * prm.scale)
            run = rust_run(sc, DT, duration, arms, motion=self.motion)
            self.cols[prm.label] = vector(self.nominal, run, self.budgets) / STEP
            self.params.append(prm)

    def explain(self, mujoco: list[Any], top: int = 5) -> list[dict[str, Any]]:
        """The ranked suspects of MuJoCo's run ``mujoco`` against the nominal Rust run (each
        with ``tied``: whether it is within :data:`TIE` of the best)."""
        r = vector(self.nominal, mujoco, self.budgets)
        ranked = rank(r, self.cols, self.params, top=top) if float(r @ r) > 0 else []
        best = ranked[0]["explained"] if ranked else 0.0
        for s in ranked:
            s["tied"] = best - s["explained"] <= TIE
        return ranked


def delta(prm: Param, size: float) -> float:
    """The change of a planted error of relative ``size``: ``size`` of the value (a position:
    of its scale, so that a zero coordinate moves too)."""
    positional = prm.unit == "m"
    return size * (prm.scale if positional or prm.value == 0 else abs(prm.value))


def plant(
    scene: Scene3, label: str, size: float
) -> tuple[Scene3, Callable[[mujoco.MjModel], None] | None]:
    """MuJoCo's side of a planted change: parameter ``label`` (:func:`parameters`) multiplied
    by :func:`delta`: ``(scene, edit)`` for :func:`dualarm.spatial.scene_check.mujoco_run`."""
    import mujoco

    params = {p.label: (p, change) for p, change in parameters(scene)}
    if label not in params:
        raise ValueError(f"no parameter {label!r}")
    prm, change = params[label]
    dv = delta(prm, size)
    head, _, rest = label.partition(" ")
    if head.startswith("arm"):
        from dualarm.spatial.scene3d import prefixes

        a = int(head[3:])
        pre = prefixes(scene)[a]
        words = rest.split(" ")
        name, what = " ".join(words[:-1]), words[-1]
        obj = mujoco.mjtObj

        def edit(m: mujoco.MjModel) -> None:
            if what in ("armature", "damping"):
                j = mujoco.mj_name2id(m, obj.mjOBJ_JOINT, f"{pre}{name}")
                arr = m.dof_armature if what == "armature" else m.dof_damping
                arr[m.jnt_dofadr[j]] += dv
                return
            body, kind = (" ".join(words[:-2]), words[-2]) if len(words) > 2 else (name, what)
            b = mujoco.mj_name2id(m, obj.mjOBJ_BODY, f"{pre}{body}")
            if what == "mass":
                m.body_mass[mujoco.mj_name2id(m, obj.mjOBJ_BODY, f"{pre}{name}")] += dv
            elif kind == "com":
                m.body_ipos[b]["xyz".index(what)] += dv
                m.body_sameframe[b] = 0  # else MuJoCo keeps the centre of mass at the origin
            elif kind == "inertia":
                m.body_inertia[b][int(what) - 1] += dv
            elif kind == "offset":
                m.body_pos[b]["xyz".index(what)] += dv
            else:
                raise ValueError(label)

        return scene, edit
    sc, _ = change(dv)
    return sc, None
