"""A 3-D scenario in closed loop on both plants, and its levels L3 and L4.

The Rust controller (:meth:`dualarm._core.Controller.spatial`: RAC or impedance, as the
scenario says) drives the Rust plant (:class:`dualarm._core.SpatialPlant`, the run in the core)
and the MuJoCo reference model of the same scene (:func:`dualarm.spatial.scene3d.mujoco_model`, the
loop here). Each control period MuJoCo's state is read as the controller sees the Rust plant's:
the joints, the object frame's pose and twist (MuJoCo's free joint: linear velocity of the
frame's origin in the world, angular velocity in the body frame, turned into the world), and
each hand's wrench on the object from MuJoCo's own passive forces of the pad joints
(``qfrc_passive`` of the sprung slides, along the hand's axes, and of the sprung ball, in the
pad's frame: what a wrist sensor under the pad reads). The torques go into ``qfrc_applied``,
held over the period. Both traces have the fields of :func:`dualarm._core.spatial_trace_fields`.

- **L3** (:func:`l3_checks`): the difference of the two runs per signal (joints, torques, the
  object's position and attitude, each internal component) against ``WELD_K x floor``
  (:func:`dualarm.gate.floor.weld_checks`), the floor
  measured by reruns as L2 does (:mod:`dualarm.spatial.scene_check`: the Rust plant at half its
  step,
  MuJoCo at half its step, MuJoCo with the welds' time constant halved, weighted 4/3).
- **L4** (:func:`l4_checks`): the claims on each plant: every internal component within 1 % of
  its setpoint over the last 0.5 s, the object's final position within 1 mm and attitude within
  1 mrad of the reference (a point grasp's rotation about the line through the hands, which it
  cannot control, left out), and, where the arms are redundant, null motion raising every arm's
  manipulability over the same run with ``kappa = 0`` (:func:`null_motion_check`: an arm whose
  effect is within the two plants' noise is left out, named).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dualarm.gate.checks import Check
from dualarm.gate.floor import weld_checks

if TYPE_CHECKING:
    import mujoco

    from dualarm._core import Controller
    from dualarm.spatial.arms import Arm3
    from dualarm.spatial.scene3d import Scene3

#: Physics step of both plants, s (MuJoCo's welds need at most half their 0.25 ms).
DT = 1e-4
#: L4: the settled window (s), the internal-force tolerance (relative to each setpoint), the
#: final pose tolerances (m, rad).
SETTLE = 0.5
FORCE_TOL = 0.01
POSITION_TOL = 1e-3
ANGLE_TOL = 1e-3


def load_scenario(
    path: str | PathLike[str], scene_file: str | PathLike[str] | None = None
) -> tuple[str, Path]:
    """A 3-D scenario file: its text (checked by the core when a controller is built) and its
    scene: ``scene_file`` when given (``--scene``; the scenario's ``scene`` key is then not
    needed), else the one it names (``scene``, relative to the scenario's folder)."""
    from dualarm.errors import ModelError
    from dualarm.inputs import parse_json, read_text

    path = Path(path)
    text = read_text(path, "3-D scenario file")  # the size cap, UTF-8, one line naming the file
    doc = parse_json(text, path, "3-D scenario file")
    if scene_file is not None:
        return text, Path(scene_file)
    scene = doc.get("scene") if isinstance(doc, dict) else None
    if not isinstance(scene, str) or not scene:
        raise ModelError(f"{path}: scene: missing (the scene file this scenario runs on)")
    return text, path.parent / scene


@dataclass(frozen=True)
class Sides:
    """What each plant of a run is built from: the Rust side's scene and arms (``None``: read
    from the scene's files) — also the controller's model —, and MuJoCo's scene with an edit
    of its compiled model (:func:`dualarm.spatial.scene3d.mujoco_model`). Equal sides are a correct
    model; a planted error makes them differ."""

    rust: Scene3
    mujoco: Scene3
    arms: tuple[Arm3, ...] | None = None
    edit: Callable[..., Any] | None = None

    @classmethod
    def same(cls, scene: Scene3) -> Sides:
        """Both plants of ``scene`` as its files say (the arms read from them once, here, for
        every run and controller built on these sides)."""
        from dualarm.spatial.scene3d import arms_of

        return cls(scene, scene, arms=tuple(arms_of(scene)))


@dataclass(frozen=True)
class SpatialSetup:
    """What your own controller of a 3-D scene is constructed with (``Class(setup)``; the
    protocol is the planar one with the scene's sizes, README "Bring your own controller"):
    the scenario file's keys (``scenario``: trajectory, setpoints, gains as written), the scene
    (:class:`dualarm.spatial.scene3d.Scene3`), the Rust arms of the scene's files, one per arm
    (:class:`dualarm._core.SpatialArm`: kinematics, ``M``, ``h``, Jacobians at their base
    poses), the control period ``dt`` (s), the joints per arm, the wrench's size (3 per hand
    for a point grasp, 6 for a rigid one: 6 and 12 for two arms) and the internal components'
    names."""

    scenario: dict[str, Any]
    scene: object
    arms: tuple[Any, ...]
    dt: float
    joints: tuple[Any, ...]
    wrench: int
    internal_names: tuple[Any, ...]


def setup(sides: Sides, text: str, file: str) -> SpatialSetup:
    """The :class:`SpatialSetup` of scenario ``text`` on the Rust side's model."""
    from dualarm.spatial.scene3d import arms_of

    ctl = controller(sides, text, file)
    arms = sides.arms if sides.arms is not None else tuple(arms_of(sides.rust))
    return SpatialSetup(
        scenario=json.loads(text),
        scene=sides.rust,
        arms=arms,
        dt=ctl.dt,
        joints=tuple(a.n for a in arms),
        wrench=len(arms) * sides.rust.grasp.per_hand,
        internal_names=tuple(ctl.internal_names),
    )


def controller(sides: Sides, text: str, file: str, user: Any = None) -> Controller:
    """The Rust controller of scenario ``text`` on the Rust side's model (its initial state);
    ``user``: your own controller (class, factory or instance, or a
    :class:`dualarm.isolation.Isolated` one) instead, constructed with :func:`setup` and run
    by the core with its observer (:meth:`dualarm._core.Controller.spatial`'s ``python``)."""
    from dualarm import _core
    from dualarm.spatial import scene3d

    plant = scene3d.rust_plant(sides.rust, arms=sides.arms)
    if user is None:
        return _core.Controller.spatial(plant, text, file)
    from dualarm.controllers import Library, instance, scene_document

    if isinstance(user, Library):  # in this process, no Python per period
        doc = scene_document(sides.rust)
        return _core.Controller.spatial(
            plant, text, file, library=user.core, scene=doc[0], scene_file=doc[1]
        )
    obj = instance(user, setup(sides, text, file))
    return _core.Controller.spatial(plant, text, file, python=obj)


def rust_trace(
    sides: Sides, text: str, file: str, dt: float = DT, user: Any = None
) -> dict[str, Any]:
    """The scenario on the Rust plant (physics step ``dt``; ``user``: :func:`controller`); a
    run that stops early keeps its rows and says why in ``failure``."""
    from dualarm.spatial import scene3d

    plant = scene3d.rust_plant(sides.rust, arms=sides.arms)
    from dualarm.controllers import with_user_diagnostics

    ctl = controller(sides, text, file, user)
    return with_user_diagnostics(ctl.run(plant, substeps(ctl.dt, dt)), ctl)


def substeps(period: float, dt: float) -> int:
    """Physics steps per control period (a whole number, else bad input)."""
    from dualarm.errors import ValidationError

    n = int(round(period / dt))
    if n < 1 or abs(n * dt - period) > 1e-9 * period:
        raise ValidationError(f"control period {period} s is not a multiple of the step {dt} s")
    return n


class MujocoScene:
    """The MuJoCo reference model of a scene with the addresses its loop reads and writes."""

    def __init__(
        self,
        scene: Scene3,
        dt: float,
        solref: tuple[float, float] | None = None,
        edit: Callable[[mujoco.MjModel], object] | None = None,
        variant: str = "pads",
    ) -> None:
        import mujoco

        from dualarm.spatial import scene3d
        from dualarm.spatial.arms import quat_matrix

        solref = scene3d.WELD_SOLREF if solref is None else solref
        self.m, self.d, names = scene3d.mujoco_model(scene, dt, solref, edit, variant)
        self.variant = variant
        self.arms = len(scene.files)
        self.qpos = np.concatenate(names["qpos"]).astype(int)
        self.dof = np.concatenate(names["dof"]).astype(int)
        self.free, self.free_dof = names["free"], names["free_dof"]
        self.grasp = scene.grasp
        self.obj = self.m.body("object").id
        self.pads, self.hand_off, self.slides, self.balls = [], [], [], []
        for i in range(self.arms):
            pad = self.m.body(f"pad{i}").id
            self.pads.append(pad)
            self.hand_off.append(quat_matrix(self.m.body_quat[pad]))
            if variant == "contact":
                continue
            jid = [
                mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, f"pad{i}_s{a}")
                for a in range(3)
            ]
            self.slides.append(np.array([self.m.jnt_dofadr[j] for j in jid]))
            b = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, f"pad{i}_ball")
            self.balls.append(np.arange(3) + self.m.jnt_dofadr[b])

    def native_layout(self, substeps: int) -> dict[str, Any]:
        """The element indices the native loop reads and writes
        (:func:`dualarm._core.mujoco_spatial_run`)."""
        return {
            "qadr": [int(x) for x in self.qpos],
            "vadr": [int(x) for x in self.dof],
            "substeps": [int(substeps)],
            "free_q": [int(self.free)],
            "free_v": [int(self.free_dof)],
            "obj": [int(self.obj)],
            "grasp": self.grasp,
            "pad": [int(p) for p in self.pads],
            "hoff": [float(x) for h in self.hand_off for x in np.asarray(h).ravel()],
            "slide": [int(x) for s in self.slides for x in s],
            "ball": [int(b[0]) for b in self.balls],
        }

    def measure(self) -> tuple[Any, ...]:
        """``(q, qd, pos, quat, twist, wrench, t)`` at the current state (after ``mj_forward``),
        with MuJoCo's own products (``mju_mulMatVec3``, ``mju_mulMatMat``), as the
        native loop computes them."""
        import mujoco

        d = self.d
        f = self.free
        pos, quat = d.qpos[f : f + 3].copy(), d.qpos[f + 3 : f + 7].copy()
        v = d.qvel[self.free_dof : self.free_dof + 6]
        w = np.zeros(3)
        mujoco.mju_mulMatVec3(w, d.xmat[self.obj], v[3:].copy())
        twist = np.r_[v[:3], w]
        if self.variant == "contact":
            wrench = self.contact_forces()
        else:
            wrench = self.pad_wrenches()
        return (
            d.qpos[self.qpos].copy(),
            d.qvel[self.dof].copy(),
            pos,
            quat,
            twist,
            wrench,
            float(d.time),
        )

    def _finger_contacts(self) -> Iterator[tuple[int, Any, np.ndarray]]:
        """Contact variant: ``(fingertip i, contact, f6)`` for each MuJoCo contact of a
        fingertip, ``f6`` its ``mj_contactForce`` (contact frame: normal, then tangential;
        MuJoCo's force on ``geom2``)."""
        import mujoco

        from dualarm.spatial.scene3d import finger_contacts

        m, d = self.m, self.d
        for i in range(2):
            for j in finger_contacts(m, d, i):
                f6 = np.zeros(6)
                mujoco.mj_contactForce(m, d, j, f6)
                yield i, d.contact[j], f6

    def contact_forces(self) -> np.ndarray:
        """Contact variant: each fingertip's force on the object (world, N), the sum over its
        contacts of ``frame^T f`` (negated when the fingertip is ``geom2``)."""
        import mujoco

        out = np.zeros(6)
        fw = np.zeros(3)
        fingers = [self.m.geom(f"finger{i}").id for i in range(2)]
        for i, con, f6 in self._finger_contacts():
            mujoco.mju_mulMatTVec3(fw, con.frame, f6[:3])
            out[3 * i : 3 * i + 3] += -fw if con.geom2 == fingers[i] else fw
        return out

    def contact_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Contact variant: each fingertip's deepest penetration ``-dist`` (m; 0 without
        contact) and its largest use of the friction cone ``|f_t| / (mu f_n)`` over its
        contacts (0 without contact)."""
        delta, cone = np.zeros(2), np.zeros(2)
        for i, con, f6 in self._finger_contacts():
            delta[i] = max(delta[i], -float(con.dist))
            mu = float(con.friction[0])
            use = np.inf if f6[0] <= 0 else float(np.hypot(f6[1], f6[2]) / (mu * f6[0]))
            cone[i] = max(cone[i], use)
        return delta, cone

    def pad_wrenches(self) -> np.ndarray:
        """Pads variant: each pad's wrench on the object (world) from the pad joints' passive
        forces (module doc)."""
        import mujoco

        d = self.d
        parts = []
        for i in range(self.arms):
            pad = self.pads[i]
            r_h = np.zeros((3, 3))
            rb = d.xmat[self.m.body_parentid[pad]].reshape(3, 3)
            mujoco.mju_mulMatMat(r_h, rb, self.hand_off[i])
            f_i = np.zeros(3)
            mujoco.mju_mulMatVec3(f_i, r_h.ravel(), d.qfrc_passive[self.slides[i]].copy())
            parts.append(f_i)
            if self.grasp.has_moment:
                n_i = np.zeros(3)
                mujoco.mju_mulMatVec3(n_i, d.xmat[pad], d.qfrc_passive[self.balls[i]].copy())
                parts.append(n_i)
        return np.concatenate(parts)


def period(ms: MujocoScene, ctl: Controller, n: int) -> tuple[dict[str, Any] | None, str | None]:
    """One control period of MuJoCo's loop in Python (the core loop's order, as the native one
    runs it): the measurement, ``ctl``'s step and its diagnostics, the row (a contact variant's
    with ``delta`` and ``cone``: :meth:`MujocoScene.contact_state`), the core's divergence test
    on it, then the torques held over ``n`` MuJoCo steps. Returns the row (None when the
    controller refused the step) and why the run must stop (None to go on): the refusal, the
    divergence, a MuJoCo warning or a state not finite."""
    import mujoco

    from dualarm.errors import DualArmError

    m, d = ms.m, ms.d
    mujoco.mj_forward(m, d)
    q, qd, pos, quat, twist, wrench, t = ms.measure()
    try:
        tau, diag = ctl.step(t, np.concatenate([q, pos, quat]), np.concatenate([qd, twist]), wrench)
    except DualArmError as e:  # the core loop's Stop::Controller
        return None, f"controller at t = {t:.4f} s: {e}"
    row = {"t": [t], "q": q, "qd": qd, "tau": tau, "pos": pos, "quat": quat, "twist": twist,
           "F": wrench, **diag}  # fmt: skip
    if ms.variant == "contact":
        row["delta"], row["cone"] = ms.contact_state()
    if ctl.diverged():  # the core loop's test, on the row just recorded
        return row, f"diverged at t = {t:.4f} s"
    d.qfrc_applied[ms.dof] = tau
    mujoco.mj_step(m, d, nstep=n)
    bad = [mujoco.mjtWarning(w).name for w in range(len(d.warning)) if d.warning[w].number]
    if bad:
        return row, f"MuJoCo warned {', '.join(bad)} by t = {d.time:.4f} s"
    if not np.isfinite(d.qpos).all():
        return row, f"MuJoCo's state is not finite at t = {d.time:.4f} s"
    return row, None


def mujoco_trace(
    sides: Sides,
    text: str,
    file: str,
    dt: float = DT,
    solref: tuple[float, float] | None = None,
    loop: str = "native",
    variant: str = "pads",
    user: Any = None,
) -> dict[str, Any]:
    """The scenario on MuJoCo's model (step ``dt``, the welds' ``solref``), driven by the
    controller of the Rust side's model: in the native loop
    (:func:`dualarm._core.mujoco_spatial_run`, the GIL released) or, ``loop="python"``, in
    the loop below, which makes the same MuJoCo calls in the same order (the native one is
    tested equal to it to the bit). ``variant="contact"``: the contact variant
    (:func:`dualarm.spatial.scene3d.mujoco_model`), in the loop below; its ``wrench`` is the
    fingertips' contact forces and its trace has two more fields, ``delta`` and ``cone``
    (per fingertip the penetration, m, and the friction cone's use:
    :meth:`MujocoScene.contact_state`). ``user``: your own controller (:func:`controller`).
    A run that stops early (a MuJoCo warning or a state not finite, a refused step, the core's
    divergence test) keeps its rows and says why in ``failure``, in either loop."""
    from dualarm import _core
    from dualarm.controllers import with_user_diagnostics

    ctl = controller(sides, text, file, user)
    n = substeps(ctl.dt, dt)
    ms = MujocoScene(sides.mujoco, dt, solref, sides.edit, variant)
    m, d = ms.m, ms.d
    contact = variant == "contact"
    if loop == "native" and not contact:
        from dualarm.errors import ValidationError
        from dualarm.reference.mujoco_plant import NATIVE_UNAVAILABLE

        if NATIVE_UNAVAILABLE:
            raise ValidationError(f"the native MuJoCo loop cannot run: {NATIVE_UNAVAILABLE}")
        tr = _core.mujoco_spatial_run(ctl, m, d, ms.native_layout(n), False)
        return with_user_diagnostics(tr, ctl)
    from dualarm.outputs.trace import SPATIAL_EXTRA, SPATIAL_FIELDS

    names = [f["name"] for f in SPATIAL_FIELDS + (SPATIAL_EXTRA if contact else [])]
    rows: dict[str, list[Any]] = {k: [] for k in names}
    failure = None
    for k in range(ctl.periods):
        if k % 256 == 0 and _core.cancelled():
            raise KeyboardInterrupt  # the harness cancels the runs in its worker threads
        row, failure = period(ms, ctl, n)
        if row is not None:
            for key in names:
                rows[key].append(np.asarray(row[key], float))
        if failure:
            break
    out: dict[str, Any] = {k: np.array(v) for k, v in rows.items()}
    if failure:
        out["failure"] = failure
    return with_user_diagnostics(out, ctl)


def _angles(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Rotation angle between rows of attitude quaternions, rad (exact for tiny angles)."""
    w = np.abs((qa * qb).sum(axis=1))
    v = qa[:, :1] * qb[:, 1:] - qb[:, :1] * qa[:, 1:] - np.cross(qa[:, 1:], qb[:, 1:])
    result: np.ndarray = 2.0 * np.arctan2(np.linalg.norm(v, axis=1), w)
    return result


def _swing_angles(qa: np.ndarray, qb: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Per row the angle of ``qa qb^-1`` once its twist about ``R(qb) axis`` (``axis`` in the
    object frame: a point grasp's free spin about the line through the hands) is taken out
    (the swing of the swing-twist decomposition), rad."""
    from dualarm.spatial.arms import quat_matrix

    w = qa[:, 0] * qb[:, 0] + (qa[:, 1:] * qb[:, 1:]).sum(axis=1)
    v = qb[:, :1] * qa[:, 1:] - qa[:, :1] * qb[:, 1:] - np.cross(qa[:, 1:], qb[:, 1:])
    e = np.array([quat_matrix(q) @ axis for q in qb])
    vt = (v * e).sum(axis=1)
    n = np.hypot(w, vt)
    n[n == 0] = 1.0
    tw, tv = w / n, vt / n  # the twist (tw, tv e), a unit quaternion
    # swing = (w, v) (tw, -tv e): vector part w (-tv e) + tw v - v x (tv e)
    sv = -w[:, None] * tv[:, None] * e + tw[:, None] * v - np.cross(v, tv[:, None] * e)
    sw = w * tw + vt * tv
    result: np.ndarray = 2.0 * np.arctan2(np.linalg.norm(sv, axis=1), np.abs(sw))
    return result


def diffs(
    a: dict[str, Any],
    b: dict[str, Any],
    internal_names: Sequence[str],
    spin_axis: Sequence[float] | np.ndarray | None = None,
) -> dict[str, Any]:
    """Per signal the largest difference of two traces (``spin_axis``: the object-frame axis
    whose rotation the attitude's difference leaves out, :func:`_swing_angles`)."""
    if spin_axis is None:
        angle = _angles(a["quat"], b["quat"])
    else:
        angle = _swing_angles(a["quat"], b["quat"], np.asarray(spin_axis, float))
    out = {
        "joints": float(np.abs(a["q"] - b["q"]).max()),
        "torques": float(np.abs(a["tau"] - b["tau"]).max()),
        "object position": float(np.abs(a["pos"] - b["pos"]).max()),
        "object angle": float(angle.max()),
    }
    for c, name in enumerate(internal_names):
        out[f"internal {name}"] = float(np.abs(a["V_I"][:, c] - b["V_I"][:, c]).max())
    return out


def units(internal_names: Sequence[str]) -> dict[str, Any]:
    u = {"joints": "rad", "torques": "N m", "object position": "m", "object angle": "rad"}
    for name in internal_names:
        u[f"internal {name}"] = "N m" if name.startswith(("torsion", "bending")) else "N"
    return u


def l3_jobs(sides: Sides, text: str, file: str, user: Any = None) -> dict[str, Any]:
    """The runs L3 compares, as calls (:func:`run_jobs`): ``rust``, ``rust_half`` (half the
    step), ``mujoco``, ``mujoco_half``, ``mujoco_weld`` (half the step, the welds' time
    constant halved)."""
    from dualarm.spatial.scene3d import WELD_SOLREF

    weld = (WELD_SOLREF[0] / 2, WELD_SOLREF[1])
    return {
        "rust": lambda: rust_trace(sides, text, file, DT, user=user),
        "rust_half": lambda: rust_trace(sides, text, file, DT / 2, user=user),
        "mujoco": lambda: mujoco_trace(sides, text, file, DT, user=user),
        "mujoco_half": lambda: mujoco_trace(sides, text, file, DT / 2, user=user),
        "mujoco_weld": lambda: mujoco_trace(sides, text, file, DT / 2, weld, user=user),
    }


def run_jobs(jobs: dict[Any, Any]) -> dict[Any, Any]:
    """Every call of ``jobs`` (name -> call), independent runs in threads (MuJoCo's steps and
    the Rust runs release the GIL): their results by name."""
    from dualarm.parallel import run_all

    return dict(zip(jobs, run_all(list(jobs.values())), strict=True))


def l3_checks(
    sides: Sides,
    text: str,
    file: str,
    label: str,
    traces: dict[str, Any] | None = None,
    user: Any = None,
    runs: dict[str, Any] | None = None,
) -> list[Check]:
    """L3 of the module doc for one scenario (``traces``: a dict the nominal traces are stored
    into; ``user``: your own controller, :func:`controller`; ``runs``: the results of
    :func:`l3_jobs` when already run)."""
    ctl = controller(sides, text, file)
    names = ctl.internal_names
    if runs is None:
        runs = run_jobs(l3_jobs(sides, text, file, user))
    rust, rust_half, muj = runs["rust"], runs["rust_half"], runs["mujoco"]
    muj_half, muj_weld = runs["mujoco_half"], runs["mujoco_weld"]
    if traces is not None:
        traces.update(rust=rust, mujoco=muj)
    if any(tr.get("failure") for tr in runs.values()):  # compared over a whole run only
        from dualarm.gate.floor import completed_check

        return [completed_check("L3", "L3", label, runs, ctl.periods)]
    compared = {
        "diff": diffs(rust, muj, names),
        "step_rust": diffs(rust, rust_half, names),
        "step_mujoco": diffs(muj, muj_half, names),
        "weld": diffs(muj_half, muj_weld, names),
    }
    return weld_checks("L3", "L3", "the closed-loop run", compared, units(names), label)


def force_scales(setpoint: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """Per internal component the scale its settled error is relative to: its setpoint's size,
    or for a zero setpoint the largest setpoint of the same unit (N or N m); NaN when every
    component of that unit is zero (nothing to be relative to: left out of the claim)."""
    sp = np.abs(np.asarray(setpoint, float))
    u = units(names)
    unit = [u[f"internal {n}"] for n in names]
    out = sp.copy()
    for c in range(len(sp)):
        if sp[c] == 0.0:
            same = [sp[k] for k in range(len(sp)) if unit[k] == unit[c]]
            out[c] = max(same) if max(same) > 0.0 else np.nan
    result: np.ndarray = out
    return result


def settled(
    tr: dict[str, Any],
    dt: float,
    scales: np.ndarray,
    axis: Sequence[float] | np.ndarray | None = None,
) -> tuple[float, float, float]:
    """Over the last :data:`SETTLE` s: the largest internal-force error relative to each
    component's scale (:func:`force_scales`; NaN ones left out); at the end, the position error
    (m) and the orientation error (rad) without the component along ``axis`` (a point grasp's
    uncontrolled axis)."""
    k = int(round(SETTLE / dt))
    keep = np.isfinite(scales)
    vi, vid = tr["V_I"][-k:, keep], tr["V_Id"][-k:, keep]
    force = float((np.abs(vi - vid) / scales[keep]).max()) if keep.any() else float("nan")
    e = tr["e"][-1]
    eo = e[3:].copy()
    if axis is not None:
        a = np.asarray(axis)
        eo -= a * (a @ eo)
    return force, float(np.linalg.norm(e[:3])), float(np.linalg.norm(eo))


def _end_axis(ctl: Controller, tr: dict[str, Any]) -> list[float] | None:
    """A point grasp's uncontrolled axis at the end of ``tr`` (``ctl``, not stepped yet,
    takes its first step at the run's last state), else None (a rigid grasp)."""
    if ctl.grasp.has_moment:  # a rigid grasp controls every axis
        return None
    x = np.concatenate([tr["q"][-1], tr["pos"][-1], tr["quat"][-1]])
    ctl.step(float(tr["t"][-1, 0]), x, np.concatenate([tr["qd"][-1], tr["twist"][-1]]), tr["F"][-1])
    return ctl.uncontrolled()


def claim_checks(
    plant: str,
    tr: dict[str, Any],
    dt: float,
    scales: np.ndarray,
    axis: Sequence[float] | np.ndarray | None,
    label: str,
    gate: bool = True,
) -> list[Check]:
    """The claims on one trace: the internal wrench settled, the final position and attitude
    (L4 of the module doc; ``gate=False``: a realism check)."""
    force, pos, ang = settled(tr, dt, scales, axis)
    left = " (the rotation about the line through the hands left out)" if axis is not None else ""
    name = f"L4 {plant} internal wrench settled"
    if np.isnan(force):
        out = [
            Check.not_applicable(
                name, "L4", FORCE_TOL, "1", label, "every setpoint is 0", gate=gate
            )
        ]
    else:
        out = [
            Check(
                name,
                "L4",
                force,
                FORCE_TOL,
                "1",
                label,
                f"max |V_I - V_Id| / scale per component over the last {SETTLE} s (scale: "
                "the setpoint, or for a zero one the largest setpoint of its unit)",
                gate=gate,
            )
        ]
    return out + [
        Check(
            f"L4 {plant} final position",
            "L4",
            pos,
            POSITION_TOL,
            "m",
            label,
            "|p_d - p| of the object frame at the end",
            gate=gate,
        ),
        Check(
            f"L4 {plant} final attitude",
            "L4",
            ang,
            ANGLE_TOL,
            "rad",
            label,
            f"|log(q_d q^-1)| at the end{left}",
            gate=gate,
        ),
    ]


def _still(text: str) -> str | None:
    """The scenario with ``kappa = 0`` (the null-motion claim's twin), or None when its
    ``kappa`` is already 0."""
    doc = json.loads(text)
    if doc["controller"].get("kappa", 0.0) == 0.0:
        return None
    doc["controller"]["kappa"] = 0.0
    return json.dumps(doc)


def l4_jobs(sides: Sides, text: str, file: str, user: Any = None) -> dict[str, Any]:
    """The reruns L4's null-motion claim compares with (``rust_still``, ``mujoco_still``:
    ``kappa = 0``), as calls (:func:`run_jobs`); none where the claim does not apply (your
    own controller, ``kappa = 0``, no redundancy)."""
    still = _still(text)
    ctl = controller(sides, text, file)
    if user is not None or still is None or len(ctl.diagnostics()["n_dot"]) == 0:
        return {}
    return {
        "rust_still": lambda: rust_trace(sides, still, file),
        "mujoco_still": lambda: mujoco_trace(sides, still, file),
    }


def l4_checks(
    sides: Sides,
    text: str,
    file: str,
    label: str,
    traces: dict[str, Any],
    user: Any = None,
    runs: dict[str, Any] | None = None,
) -> list[Check]:
    """L4 of the module doc on both plants, from the nominal ``traces`` (``rust``, ``mujoco``)
    and, where an arm is redundant and ``kappa > 0``, reruns with ``kappa = 0`` (``runs``:
    the results of :func:`l4_jobs` when already run). ``user``: the traces are of your own
    controller, which makes no claim of the paper's null motion (that check is then not
    applicable)."""
    if any(tr.get("failure") for tr in traces.values()):
        return [Check.not_applicable("L4 claims", "L4", 0.0, "1", label,
                                     "the run stopped early (L3 run completed)")]  # fmt: skip
    doc = json.loads(text)
    ctl = controller(sides, text, file)
    dt = ctl.dt
    names = ctl.internal_names
    # the uncontrolled axis at the end (the controller's kinematics after its last step)
    axis = _end_axis(ctl, traces["rust"])
    scales = force_scales(doc["internal"]["setpoint"], names)
    out = []
    for plant, tr in traces.items():
        out += claim_checks(plant, tr, dt, scales, axis, label)
    kappa = doc["controller"].get("kappa", 0.0)
    redundant = traces["rust"]["n_dot"].shape[1] > 0
    why = (
        "your own controller: no claim of the paper's null motion"
        if user is not None
        else "no redundancy or kappa = 0: no null motion to compare"
        if not redundant or kappa == 0.0
        else ""
    )
    if why:
        out.append(Check.not_applicable("L4 null motion raises w", "L4", 0.0, "1", label, why))
        return out
    if not runs:
        runs = run_jobs(l4_jobs(sides, text, file))
    base = {"rust": runs["rust_still"], "mujoco": runs["mujoco_still"]}
    if any(tr.get("failure") for tr in base.values()):
        from dualarm.gate.floor import completed_check

        out.append(completed_check("L4 kappa = 0", "L4", label, base, ctl.periods))
        return out
    # what an effect must exceed to be seen: how far the two plants' kappa = 0 runs end apart
    w_r, w_m = base["rust"]["w"][-1], base["mujoco"]["w"][-1]
    noise = float(np.max(np.abs(w_r - w_m) / np.abs(w_r)))
    for plant, tr in traces.items():
        out.append(null_motion_check(plant, tr["w"][-1] / base[plant]["w"][-1], noise, label))
    return out


def null_motion_check(plant: str, ratios: np.ndarray, noise: float, label: str) -> Check:
    """L4's null-motion claim on one plant from each arm's final manipulability over the
    ``kappa = 0`` run's (``ratios``): the smallest ratio of the arms whose effect ``|ratio -
    1|`` exceeds ``noise`` (how far the two plants' ``kappa = 0`` runs end apart) must exceed
    1. An arm whose effect is within the noise cannot show the claim either way (it starts at
    its self-motion's manipulability maximum) and is left out, named; when every arm is, the
    check is not applicable. A ratio or the noise not finite fails."""
    ratios = np.asarray(ratios, float)
    name = f"L4 {plant} null motion raises w"
    each = ", ".join(f"arm {i + 1} {r - 1:+.2e}" for i, r in enumerate(ratios))
    finite = bool(np.isfinite(ratios).all() and np.isfinite(noise))
    seen = np.abs(ratios - 1.0) > noise if finite else np.ones(len(ratios), bool)
    beside = f"beside {noise:.1e} between the two plants' kappa = 0 runs"
    if not seen.any():
        return Check.not_applicable(
            name, "L4", 1.0, "1", label,
            f"the effect of kappa on every arm, ratio - 1: {each}, is within the {noise:.1e} "
            "between the two plants' kappa = 0 runs: not visible (each arm starts at its "
            "self-motion's manipulability maximum; a larger kappa or a longer run shows it)",
            kind="min",
        )  # fmt: skip
    gain = float(ratios[seen].min()) if finite else float("nan")
    which = "smaller of both arms'" if len(ratios) == 2 else f"smallest of the {len(ratios)} arms'"
    left = [i + 1 for i in range(len(ratios)) if not seen[i]]
    if left:
        which = f"smallest of the visible arms' ({len(ratios) - len(left)} of {len(ratios)})"
    detail = (
        f"the {which} final manipulability over the run with kappa = 0 "
        f"(must exceed 1); the effect of kappa, ratio - 1: {each}, {beside} (an effect below "
        "that is not visible: a larger kappa or a longer run shows it)"
    )
    if left:
        detail += f"; left out, within it: arm {', '.join(map(str, left))}"
    return Check(name, "L4", gain, 1.0, "1", label, detail, kind="min")


#: The contact variant's realism checks (not gating): the largest difference to the Rust
#: plant each signal may show (the planar contact variant's budgets, ``tolerances.json``
#: ``L3.contact``: how far real contact may stray from the ideal grasp), the least squeeze
#: kept (penetration relative to the start's) and the largest use of the friction cone.
CONTACT_KEPT = 0.5
CONE_USE = 0.9


def squeezed_start(sides: Sides, text: str) -> tuple[Sides, str, list[Any]]:
    """The contact variant's run of scenario ``text``: both plants started squeezed (each
    hand moved into the object by ``setpoint / k_lin`` along the line through the grasp
    points, :func:`dualarm.spatial.scene3d.pressed`: the Rust plant's springs deflected as far) and
    the scenario with its squeeze from the start (``internal.ramp`` 0). Returns the sides, the
    scenario's text and the depths (m). A :class:`ModelError` when the contact variant cannot
    be built (:func:`dualarm.spatial.scene3d.contact_possible`)."""
    from dualarm.spatial.scene3d import contact_possible, pressed

    contact_possible(sides.mujoco)
    doc = json.loads(text)
    doc["internal"]["ramp"] = 0.0
    c = float(doc["internal"]["setpoint"][0])
    depth = [c / sides.mujoco.compliance[i][0] for i in range(2)]
    start = Sides(
        pressed(sides.rust, depth, sides.arms),
        pressed(sides.mujoco, depth, sides.arms),
        sides.arms,
        sides.edit,
    )
    return start, json.dumps(doc), depth


def contact_jobs(sides: Sides, text: str, file: str, user: Any = None) -> dict[str, Any]:
    """The contact variant's two runs (``rust-squeezed``, ``mujoco-contact``) as calls
    (:func:`run_jobs`) that return a run's error instead of raising it (a realism run that
    ends is a finding, not an error of the command); none when the variant cannot be built."""
    from dualarm.errors import DualArmError, ModelError

    try:
        start, squeezed, _ = squeezed_start(sides, text)
    except ModelError:
        return {}

    def caught(fn: Callable[[], dict[str, Any]]) -> Callable[[], dict[str, Any] | DualArmError]:
        def call() -> dict[str, Any] | DualArmError:
            try:
                tr = fn()
            except DualArmError as e:  # the run could not start (your controller refused)
                return e
            if tr.get("failure"):  # a run that stopped early: the finding
                from dualarm.errors import SimulationError

                return SimulationError(tr["failure"])
            return tr

        return call

    return {
        "rust-squeezed": caught(lambda: rust_trace(start, squeezed, file, user=user)),
        "mujoco-contact": caught(
            lambda: mujoco_trace(start, squeezed, file, loop="python", variant="contact", user=user)
        ),
    }


def contact_checks(
    sides: Sides,
    text: str,
    file: str,
    label: str,
    traces: dict[str, Any] | None = None,
    user: Any = None,
    runs: dict[str, Any] | None = None,
) -> list[Check]:
    """The contact variant (:func:`dualarm.spatial.scene3d.mujoco_model`) as a realism check, not
    gating: the scenario with its squeeze from the start (no ramp; the fingertips pressed in as
    the grasp springs deflect under it, :func:`dualarm.spatial.scene3d.pressed`: from zero squeeze a
    box held by friction falls) on the Rust plant and on MuJoCo's frictional contact. Per
    signal the difference against the planar contact budgets, the claims (L4) on the contact
    run, the squeeze kept (least penetration over the run relative to the start's) and the
    friction cone's use (``|f_t| / (mu f_n)``, largest over the run). ``traces``: a dict the
    two runs are stored into (``rust-squeezed``, ``mujoco-contact``); ``user``: your own
    controller (:func:`controller`); ``runs``: the results of :func:`contact_jobs` when
    already run."""
    from dualarm.errors import ModelError
    from dualarm.gate.checks import load_tolerances
    from dualarm.spatial.scene3d import contact_possible

    try:
        contact_possible(sides.mujoco)
    except ModelError as e:
        return [
            Check.not_applicable(
                "L3 contact run completed", "L3", 0.0, "1", label, str(e), gate=False
            )
        ]
    start, squeezed, depth = squeezed_start(sides, text)
    doc = json.loads(squeezed)
    names = controller(sides, squeezed, file).internal_names
    if runs is None:
        runs = run_jobs(contact_jobs(sides, text, file, user))
    rust, con = runs["rust-squeezed"], runs["mujoco-contact"]
    for run in (rust, con):
        if isinstance(run, Exception):
            why = str(run)
            return [Check("L3 contact run completed", "L3", 1.0, 0.0, "1", label, why, gate=False)]
    if traces is not None:
        traces.update({"rust-squeezed": rust, "mujoco-contact": con})
    tol = load_tolerances()["L3"]["contact"]
    keys = {
        "joints": "joints",
        "torques": "torques",
        "object position": "object_position",
        "object angle": "object_angle",
    }
    out = [Check("L3 contact run completed", "L3", 0.0, 0.0, "1", label, "MuJoCo ran", gate=False)]
    u = units(names)
    p = np.asarray(sides.rust.pad_pos, dtype=float)
    line = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    for key, v in diffs(rust, con, names, spin_axis=line).items():
        budget = float(tol[keys.get(key, "V_I")])
        out.append(
            Check(
                f"L3 contact {key}",
                "L3",
                v,
                budget,
                u[key],
                label,
                "max |Rust plant - MuJoCo contact| over the run (attitude: the spin about the "
                "line through the hands left out; realism: the planar contact variant's budget)",
                gate=False,
            )
        )
    scales = force_scales(doc["internal"]["setpoint"], names)
    ctl = controller(start, squeezed, file)
    out += claim_checks("mujoco-contact", con, ctl.dt, scales, _end_axis(ctl, con), label, False)
    kept = float((con["delta"] / np.asarray(depth)).min())
    out.append(
        Check(
            "L4 mujoco-contact squeeze kept",
            "L4",
            kept,
            CONTACT_KEPT,
            "1",
            label,
            "least fingertip penetration over the run relative to the start's (0: contact lost)",
            kind="min",
            gate=False,
        )
    )
    out.append(
        Check(
            "L4 mujoco-contact friction cone use",
            "L4",
            float(con["cone"].max()),
            CONE_USE,
            "1",
            label,
            "largest |f_t| / (mu f_n) of a fingertip over the run (1: slipping)",
            gate=False,
        )
    )
    return out
