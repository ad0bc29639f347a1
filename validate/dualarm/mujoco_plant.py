"""The MuJoCo plant: the generated MJCF driven by the Rust controller through PyO3.

Each control period (ARCHITECTURE.md, "The loop"): the plant reports ``x = [q_1, q_2, phi]``,
``v`` and the sensor forces ``F`` on the object (world frame, N) at the current state with the
previous period's torque; the Rust controller returns the torques; they are written to
``ctrl`` (motors, gear 1) and held over one RK4 step of the scenario's ``dt``; then the sensor
forces are evaluated at the new state with the held torque, exactly as the Rust plant does.

The step is ``mj_step`` taken apart so that no evaluation is wasted: the forward pass that
gives the sensor reading at ``x_k`` (torque ``tau_{k-1}``) also serves as the position and
velocity stages of the next step; only the acceleration stage is redone for ``tau_k``
(``mj_forwardSkip(mjSTAGE_VEL)``), then ``mj_RungeKutta(4)`` and the ``mj_check*`` calls that
``mj_step`` makes. It is bit-identical to ``mj_step`` followed by ``mj_forward`` (tested) and
costs one acceleration stage more than a bare ``mj_step`` (the price of the lagged sensor).
Any MuJoCo warning that appears during a step ends the run with a
:class:`dualarm.SimulationError` naming the warning, the step and the DOF.

Forces:

``pads``
    The connect rows of ``efc_force`` (``efc_type == mjCNSTR_EQUALITY``) are the world force on
    ``site1``'s body, the tip; the force the arm applies on the object (through its pad) is their
    negative. The penetration is the pad slide coordinate, the constraint violation the largest
    ``|efc_pos|`` of the connect rows.
``contact``
    ``mj_contactForce`` gives the force in the contact frame (rows of ``con.frame``: normal, t1,
    t2); the pair is (finger, object), so ``frame^T f`` is the force on the object. The
    penetration is ``-dist``; a finger without contact reports ``delta = 0`` and counts as a
    separation event.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

import dualarm
from dualarm import _core, mjcf
from dualarm.errors import SimulationError

#: MuJoCo warning names in index order of ``data.warning``.
WARNING_NAMES = sorted(
    (k for k in mujoco.mjtWarning.__members__ if k != "mjNWARNING"),
    key=lambda k: int(mujoco.mjtWarning.__members__[k]),
)


class MujocoPlant:
    """MuJoCo model of a scenario, variant ``pads`` or ``contact``.

    ``model`` overrides the physical model the MJCF is generated from (tests use it to put a
    deliberately different model under the same controller).
    """

    def __init__(self, scenario, variant: str = "pads", model=None, xml: str | None = None):
        self.scenario = scenario
        self.variant = variant
        phys = model if model is not None else scenario.model
        self.xml = xml if xml is not None else mjcf.build(phys, variant)
        self.m = mujoco.MjModel.from_xml_string(self.xml)
        self.m.opt.timestep = scenario.dt
        self.d = mujoco.MjData(self.m)
        self.n = sum(a.n for a in phys.arms)
        names = [
            f"arm{i}_j{k}" for i, a in enumerate(phys.arms, start=1) for k in range(1, a.n + 1)
        ] + ["object_x", "object_y", "object_th"]
        jids = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, nm) for nm in names]
        self.qadr = np.array([self.m.jnt_qposadr[j] for j in jids])
        self.vadr = np.array([self.m.jnt_dofadr[j] for j in jids])
        nx = self.n + 3
        # The generator puts arms then object first: read them as contiguous views.
        self.contiguous = np.array_equal(self.qadr, np.arange(nx)) and np.array_equal(
            self.vadr, np.arange(nx)
        )
        self.arm_dofs = self.vadr[: self.n]
        self.k_stiff = phys.contact["K_stiff"]
        self.d_stiff = phys.contact["D_stiff"]
        if variant == "pads":
            self.pad_q = np.array(
                [
                    self.m.jnt_qposadr[
                        mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, f"pad{i}_slide")
                    ]
                    for i in (1, 2)
                ]
            )
            self.pad_v = np.array(
                [
                    self.m.jnt_dofadr[
                        mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_JOINT, f"pad{i}_slide")
                    ]
                    for i in (1, 2)
                ]
            )
        else:
            self.finger = [
                mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_GEOM, f"arm{i}_finger")
                for i in (1, 2)
            ]
        self._f6 = np.zeros(6)
        self.reset()

    # -- state -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Initial grasp (keyframe ``grasp``), at rest, zero torque; forces evaluated."""
        mujoco.mj_resetDataKeyframe(self.m, self.d, 0)
        self.d.ctrl[:] = 0.0
        mujoco.mj_forward(self.m, self.d)
        self._wn = self.d.warning.number  # a live view
        self._warnings = self._warning_counts()
        self.steps_done = 0
        if self.variant == "pads":
            eq = np.nonzero(self.d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY)[0]
            if not np.array_equal(eq, np.arange(6)):
                raise SimulationError(f"pads variant: expected connect rows 0..5, got {eq}")

    @property
    def t(self) -> float:
        """Simulated time, s."""
        return float(self.d.time)

    def x(self) -> np.ndarray:
        """``[q_1, q_2, phi]`` (a view when the layout allows)."""
        return self.d.qpos[: self.n + 3] if self.contiguous else self.d.qpos[self.qadr]

    def v(self) -> np.ndarray:
        """``[q_dot_1, q_dot_2, phi_dot]``."""
        return self.d.qvel[: self.n + 3] if self.contiguous else self.d.qvel[self.vadr]

    def forces(self) -> np.ndarray:
        """Sensor forces on the object ``[f1x, f1y, f2x, f2y]``, world frame, N."""
        if self.variant == "pads":
            f = self.d.efc_force[:6].reshape(2, 3)[:, :2]
            return -f.reshape(4)
        out = np.zeros(4)
        for i, j, con in self._finger_contacts():
            mujoco.mj_contactForce(self.m, self.d, j, self._f6)
            fw = con.frame.reshape(3, 3).T @ self._f6[:3]
            if con.geom2 == self.finger[i]:  # force on the finger: the object gets the opposite
                fw = -fw
            out[2 * i : 2 * i + 2] += fw[:2]
        return out

    def _finger_contacts(self):
        """``(finger index, contact index, contact)`` for each MuJoCo contact of a finger."""
        for j in range(self.d.ncon):
            con = self.d.contact[j]
            for i, g in enumerate(self.finger):
                if g in (con.geom1, con.geom2):
                    yield i, j, con

    def delta(self) -> np.ndarray:
        """Penetration of each contact, m (contact: 0 without contact)."""
        if self.variant == "pads":
            return self.d.qpos[self.pad_q].copy()
        out = np.zeros(2)
        for i, _, con in self._finger_contacts():
            out[i] = max(out[i], -con.dist)
        return out

    def violation(self) -> float:
        """Largest connect-constraint violation |efc_pos|, m (pads); 0 for contact."""
        if self.variant == "pads":
            return float(np.max(np.abs(self.d.efc_pos[:6])))
        return 0.0

    # -- stepping --------------------------------------------------------------------------
    def _warning_counts(self) -> bytes:
        return self._wn.tobytes()

    def step(self, tau) -> None:
        """Hold ``tau`` (stacked, N m) over one period, then evaluate the sensor forces."""
        m, d = self.m, self.d
        d.ctrl[:] = tau
        mujoco.mj_forwardSkip(m, d, mujoco.mjtStage.mjSTAGE_VEL, 1)
        mujoco.mj_checkAcc(m, d)
        mujoco.mj_RungeKutta(m, d, 4)
        mujoco.mj_checkPos(m, d)
        mujoco.mj_checkVel(m, d)
        mujoco.mj_forward(m, d)
        self.steps_done += 1
        if self._wn.tobytes() != self._warnings:
            self._raise_warning()

    def _raise_warning(self) -> None:
        before = np.frombuffer(self._warnings, dtype=self._wn.dtype)
        i = int(np.nonzero(self._wn > before)[0][0])
        raise SimulationError(
            f"MuJoCo warning {WARNING_NAMES[i]} at step {self.steps_done} "
            f"(t = {self.t:.4f} s, info/DOF {self.d.warning[i].lastinfo})"
        )


def run_mujoco(scenario, variant: str = "pads", controller=None, model=None) -> dict:
    """Run ``scenario`` with its Rust controller (or ``controller``) on MuJoCo.

    Returns the trace with the fields of :func:`dualarm.simulate` (``delta`` from the plant,
    ``residual`` the connect violation in m) plus ``failure``, ``plant`` and ``loop_s`` (wall
    time of the stepping loop alone, s). A run that
    diverges (the Rust runner's thresholds, checked every 10 periods), hits a
    MuJoCo warning or gets a controller error stops early with ``failure`` set; the rows
    recorded so far are kept.
    """
    scenario = dualarm.as_scenario(scenario)
    plant = MujocoPlant(scenario, variant, model=model)
    ctrl = controller if controller is not None else dualarm.Controller(scenario, record=True)
    steps = scenario.steps
    d = plant.d
    nx = plant.n + 3
    fast = variant == "pads" and plant.contiguous and hasattr(ctrl, "step_rows")
    if fast:
        # Hot path: persistent views into MjData; the controller reads the connect rows,
        # writes ctrl in place and records the pad penetrations and connect violations.
        x, v, tau, pad_q = d.qpos[:nx], d.qvel[:nx], d.ctrl, d.qpos[nx : nx + 2]

        def control() -> None:
            ctrl.step_rows(d.time, x, v, d.efc_force[:6], tau, aux=[pad_q, d.efc_pos[:6]])
    else:
        tau = np.zeros(plant.n)
        delta_l, resid_l = [], []

        def control() -> None:
            delta_l.append(plant.delta())
            resid_l.append(plant.violation())
            ctrl.step_into(d.time, plant.x(), plant.v(), plant.forces(), tau)

    failure = None
    rows = 0
    t_loop = time.perf_counter()
    for k in range(steps):
        try:
            control()
        except dualarm.DualArmError as e:
            failure = f"controller at t = {plant.t:.4f} s: {e}"
            break
        rows = k + 1
        if k % 10 == 0 and _diverged(ctrl, plant.v(), plant.n):
            failure = f"diverged at t = {plant.t:.4f} s"
            break
        try:
            plant.step(tau)
        except SimulationError as e:
            failure = str(e)
            break
    t_loop = time.perf_counter() - t_loop
    tr = ctrl.trace()
    rows = min(rows, len(tr["t"]))
    if fast:
        aux = tr.pop("aux", np.zeros((0, 8)))[:rows]
        delta, resid = aux[:, :2], np.max(np.abs(aux[:, 2:8]), axis=1, initial=0.0)
    else:
        delta = np.array(delta_l[:rows]).reshape(rows, 2)
        resid = np.array(resid_l[:rows])
    out = {key: (val[:rows] if isinstance(val, np.ndarray) else val) for key, val in tr.items()}
    out["delta"] = delta
    out["residual"] = resid
    out["failure"] = failure
    out["plant"] = f"mujoco-{variant}"
    out["loop_s"] = t_loop
    if variant == "contact":
        out["events"] = contact_events(out, scenario)
    return out


def _diverged(ctrl, v, n: int) -> bool:
    """The Rust runner's divergence test: pose error above ``DIVERGED_POSE_ERROR`` (m or rad)
    or a joint rate above ``DIVERGED_JOINT_RATE`` (rad/s)."""
    e = ctrl.diagnostics()["e"]
    return bool(
        np.max(np.abs(e)) > _core.DIVERGED_POSE_ERROR
        or np.max(np.abs(v[:n])) > _core.DIVERGED_JOINT_RATE
    )


def inward_normals(theta) -> np.ndarray:
    """Inward unit normals ``nu_1 = +x_obj``, ``nu_2 = -x_obj`` (world) at orientation(s)
    ``theta``: shape ``(2, 2)`` for a scalar, ``(2, N, 2)`` for an array."""
    u = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    return np.stack([u, -u])


def contact_events(tr: dict, scenario, slip_ratio: float = 0.99) -> list[dict]:
    """Separation and slip events of a contact-variant trace: a contact whose penetration is
    0 (no MuJoCo contact) starts a separation; one whose tangential force reaches
    ``slip_ratio`` of the friction cone (``mu = mjcf.FRICTION``) starts a slip. Each event has
    ``kind, contact, t_start, t_end`` (s)."""
    events = []
    t = tr["t"]
    if len(t) == 0:
        return events
    normals = inward_normals(tr["phi"][:, 2])
    for i in range(2):
        f = tr["F"][:, 2 * i : 2 * i + 2]
        nu = normals[i]
        fn = np.sum(f * nu, axis=1)
        ft = np.abs(f[:, 0] * -nu[:, 1] + f[:, 1] * nu[:, 0])
        sep = tr["delta"][:, i] <= 0.0
        slip = (~sep) & (ft >= slip_ratio * mjcf.FRICTION * np.maximum(fn, 0.0)) & (fn > 0)
        for kind, mask in (("separation", sep), ("slip", slip)):
            k = 0
            while k < len(mask):
                if mask[k]:
                    j = k
                    while j + 1 < len(mask) and mask[j + 1]:
                        j += 1
                    events.append(
                        {
                            "kind": kind,
                            "contact": i + 1,
                            "t_start": float(t[k]),
                            "t_end": float(t[j]),
                        }
                    )
                    k = j + 1
                else:
                    k += 1
    return sorted(events, key=lambda e: e["t_start"])
