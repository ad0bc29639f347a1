"""The MuJoCo plant: the generated MJCF driven by the Rust controller through PyO3.

Each control period (ARCHITECTURE.md, "The loop"): the plant reports ``x = [q_1, q_2, phi]``,
``v`` and the sensor forces ``F`` on the object (world frame, N) at the current state with the
previous period's torque; the Rust controller returns the torques; they are written to
``ctrl`` (motors, gear 1) and held over one ``mj_step`` (RK4, the scenario's ``dt``); then
``mj_forward`` evaluates the sensor forces at the new state with the held torque, exactly as
the Rust plant does. Any MuJoCo warning that appears during a step ends the run with a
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

import mujoco
import numpy as np

import dualarm
from dualarm import mjcf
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
        for j in range(self.d.ncon):
            con = self.d.contact[j]
            for i, g in enumerate(self.finger):
                if g in (con.geom1, con.geom2):
                    mujoco.mj_contactForce(self.m, self.d, j, self._f6)
                    frame = con.frame.reshape(3, 3)
                    fw = frame.T @ self._f6[:3]
                    if con.geom2 == g:  # force on the finger: the object gets the opposite
                        fw = -fw
                    out[2 * i : 2 * i + 2] += fw[:2]
        return out

    def delta(self) -> np.ndarray:
        """Penetration of each contact, m (contact: 0 without contact)."""
        if self.variant == "pads":
            return self.d.qpos[self.pad_q].copy()
        out = np.zeros(2)
        for j in range(self.d.ncon):
            con = self.d.contact[j]
            for i, g in enumerate(self.finger):
                if g in (con.geom1, con.geom2):
                    out[i] = max(out[i], -con.dist)
        return out

    def violation(self) -> float:
        """Largest connect-constraint violation |efc_pos|, m (pads); 0 for contact."""
        if self.variant == "pads":
            return float(np.max(np.abs(self.d.efc_pos[:6])))
        return 0.0

    # -- stepping --------------------------------------------------------------------------
    def _warning_counts(self) -> np.ndarray:
        return np.array([self.d.warning[i].number for i in range(len(WARNING_NAMES))])

    def step(self, tau) -> None:
        """Hold ``tau`` (stacked, N m) over one period, then evaluate the sensor forces."""
        self.d.ctrl[:] = tau
        mujoco.mj_step(self.m, self.d)
        mujoco.mj_forward(self.m, self.d)
        self.steps_done += 1
        counts = self._warning_counts()
        new = np.nonzero(counts > self._warnings)[0]
        if new.size:
            i = int(new[0])
            raise SimulationError(
                f"MuJoCo warning {WARNING_NAMES[i]} at step {self.steps_done} "
                f"(t = {self.t:.4f} s, info/DOF {self.d.warning[i].lastinfo})"
            )
        if not (np.all(np.isfinite(self.d.qpos)) and np.all(np.isfinite(self.d.qvel))):
            raise SimulationError(f"non-finite MuJoCo state at step {self.steps_done}")


def run_mujoco(scenario, variant: str = "pads", controller=None, model=None) -> dict:
    """Run ``scenario`` with its Rust controller (or ``controller``) on MuJoCo.

    Returns the trace with the fields of :func:`dualarm.simulate` (``delta`` from the plant,
    ``residual`` the connect violation in m) plus ``warnings`` and ``failure``. A run that
    diverges (pose error > 0.5 or joint rate > 100 rad/s), hits a MuJoCo warning or gets a
    controller error stops early with ``failure`` set; the rows recorded so far are kept.
    """
    scenario = dualarm.as_scenario(scenario)
    plant = MujocoPlant(scenario, variant, model=model)
    ctrl = controller if controller is not None else dualarm.Controller(scenario, record=True)
    steps = scenario.steps
    delta = np.zeros((steps, 2))
    resid = np.zeros(steps)
    tau = np.zeros(plant.n)
    failure = None
    k = 0
    for k in range(steps):
        delta[k] = plant.delta()
        resid[k] = plant.violation()
        try:
            ctrl.step_into(plant.t, plant.x(), plant.v(), plant.forces(), tau)
        except dualarm.DualArmError as e:
            failure = f"controller at t = {plant.t:.4f} s: {e}"
            break
        d = ctrl.diagnostics() if _needs_check(k) else None
        if d is not None and (
            np.max(np.abs(d["e"])) > 0.5 or np.max(np.abs(plant.v()[: plant.n])) > 100.0
        ):
            failure = f"diverged at t = {plant.t:.4f} s"
            k += 1
            break
        try:
            plant.step(tau)
        except SimulationError as e:
            failure = str(e)
            k += 1
            break
    else:
        k = steps
    tr = ctrl.trace()
    rows = min(k, len(tr["t"]))
    out = {key: (val[:rows] if isinstance(val, np.ndarray) else val) for key, val in tr.items()}
    out["delta"] = delta[:rows]
    out["residual"] = resid[:rows]
    out["failure"] = failure
    out["plant"] = f"mujoco-{variant}"
    return out


def _needs_check(k: int) -> bool:
    """Divergence is checked every 10 periods (cheap, and fast enough to stop a blow-up)."""
    return k % 10 == 0
