"""The MuJoCo plant: an MJCF model (generated, or the user's own) driven by the Rust controller.

Each control period: the plant reports ``x = [q_1, q_2, phi]``, ``v`` and the sensor forces
``F`` on the object (world frame, N) at the current state with the previous period's torque;
the controller returns the torques; they are written to ``ctrl`` (motors, gear 1) and held
over the period, which MuJoCo integrates as ``substeps`` RK4 steps of ``dt / substeps``
(physics faster than control, as on hardware); then the sensors are evaluated at the new state
with the held torque, exactly as the Rust plant does. ``substeps = 1`` is one ``mj_step`` per
period. Every MuJoCo call that steps or evaluates goes through :meth:`MujocoPlant.guard`: a
MuJoCo warning that appears ends the run with a :class:`dualarm.SimulationError` naming the
warning, the step, the DOF and MuJoCo's text. The module installs MuJoCo's warning handler
(unless one is set already), so a warning is neither printed nor written to
``MUJOCO_LOG.TXT`` in the working folder.

One physical force on both plants: ``F`` is the force the arm side exerts on the object at each
contact.

``pads``
    Read from MuJoCo's own ``force`` sensors ``pad{i}_force`` on the pad sites: the interaction
    force between the pad and its parent, the object (``mj_rnePostConstraint``), in the site
    frame; the sensor gives the force on the pad, so the force on the object is
    ``-site_xmat @ s``. It excludes the pad's own inertia ``m_pad a_pad`` (the connect force on
    the tip includes it), as the Rust plant's pad-to-object force does. The penetration is the
    pad slide coordinate, the constraint violation the largest ``|efc_pos|`` of the connects.
``contact``
    ``mj_contactForce`` gives the force in the contact frame (rows of ``con.frame``: normal, t1,
    t2); the pair is (finger, object), so ``frame^T f`` is the force on the object. The
    penetration is ``-dist``; a finger without contact reports ``delta = 0`` and counts as a
    separation event.

Two loops run these periods and give the same trace bit for bit (tested): the native loop
(``loop="native"``, the default; :func:`dualarm._core.mujoco_run`: the whole run in Rust against
the installed mujoco package's own ``libmujoco``, GIL released, MuJoCo's profiling-timer
callback ``mjcb_time`` cleared for the run) and this module's Python loop (``loop="python"``,
the reference). Both split the first RK4 step of a period as :func:`first_substep` does. The
environment variable ``DUALARM_MUJOCO_LOOP=python`` makes the Python loop the default.

A model is read through the names of :mod:`dualarm.reference.mjcf` (``arm{i}_j{k}``,
``object_x`` ...), looked up once into :class:`dualarm.reference.elements.Elements`; a missing
or mismatched element is a :class:`dualarm.ModelError` that names it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from os import PathLike
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dualarm._core import Controller, Model, Object, Scenario

import os
import time
from pathlib import Path

import mujoco
import numpy as np

from dualarm import _core
from dualarm.controllers import as_scenario
from dualarm.errors import (
    DimensionError,
    DualArmError,
    ModelError,
    NonFiniteError,
    SimulationError,
    ValidationError,
)
from dualarm.outputs.trace import Trace
from dualarm.reference import mjcf
from dualarm.reference.elements import Elements
from dualarm.reference.mujoco_log import take_warning_text  # installs the handler

#: MuJoCo warning names in index order of ``data.warning``.
WARNING_NAMES = sorted(
    (k for k in mujoco.mjtWarning.__members__ if k != "mjNWARNING"),
    key=lambda k: int(mujoco.mjtWarning.__members__[k]),
)

LOOPS = ("native", "python")


def _load_native() -> str | None:
    """Take the mujoco package's own library for the native loop; the reason when it cannot."""
    pkg = Path(mujoco.__file__).parent
    libs = sorted(pkg.glob("libmujoco.so*")) or sorted(pkg.glob("libmujoco*.dylib"))
    if not libs:
        return f"{pkg}: no libmujoco shared library in the mujoco package"
    try:
        _core.load_mujoco(libs[0])
    except ImportError as e:
        return str(e)
    return None


#: Why the native loop cannot run here (None: it can).
NATIVE_UNAVAILABLE = _load_native()


def default_loop() -> str:
    """``native`` unless ``DUALARM_MUJOCO_LOOP`` says ``python``."""
    v = os.environ.get("DUALARM_MUJOCO_LOOP", "native").strip() or "native"
    if v not in LOOPS:
        raise ValidationError(f"DUALARM_MUJOCO_LOOP={v!r}: expected one of {', '.join(LOOPS)}")
    return v


def _resolve_loop(loop: str | None) -> str:
    """``loop`` checked (None: :func:`default_loop`); a named error when the native loop is
    asked for and cannot run here."""
    loop = default_loop() if loop is None else loop
    if loop not in LOOPS:
        raise ValidationError(f"loop={loop!r}: expected one of {', '.join(LOOPS)}")
    if loop == "native" and NATIVE_UNAVAILABLE:
        raise SimulationError(
            f"the native MuJoCo loop cannot run: {NATIVE_UNAVAILABLE} "
            "(DUALARM_MUJOCO_LOOP=python runs the Python loop)"
        )
    return loop


def first_substep(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    """``mj_step`` with its forward pass split, for the first RK4 step of a period: the state
    is the one the period's sensors were evaluated at (the previous period's closing
    ``mj_forward``), so only the acceleration stage is recomputed for the new controls, and
    without the sensors (the RK4 stages skip them too; the period's closing ``mj_forward``
    evaluates them before anything reads them). ``mj_step`` under RK4 is ``mj_checkPos,
    mj_checkVel, mj_forward, mj_checkAcc, mj_RungeKutta(4)``; this is the same with
    ``mj_forwardSkip(mjSTAGE_VEL, skipsensor=1)``, so the state and the sensors read are the
    same bit for bit (tested), at one position, velocity and sensor pass less per period."""
    mujoco.mj_checkPos(m, d)
    mujoco.mj_checkVel(m, d)
    mujoco.mj_forwardSkip(m, d, mujoco.mjtStage.mjSTAGE_VEL, 1)
    mujoco.mj_checkAcc(m, d)
    mujoco.mj_RungeKutta(m, d, 4)


def can_split(m: mujoco.MjModel) -> bool:
    """Whether :func:`first_substep` is ``mj_step`` for this model (RK4, no fwd/inv check)."""
    return m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and not (
        m.opt.enableflags & mujoco.mjtEnableBit.mjENBL_FWDINV
    )


def warning_message(index: int, period: int, t: float, lastinfo: int) -> str:
    """The named stop of a MuJoCo warning (both loops): its name, the control period, the
    time the physics step started from, MuJoCo's info/DOF and its text."""
    return (
        f"MuJoCo warning {WARNING_NAMES[index]} in control period {period} "
        f"(the physics step from t = {t:.6f} s; info/DOF {lastinfo})" + take_warning_text()
    )


def native_failure(res: dict[str, Any]) -> str | None:
    """Why a native run or replay stopped (its ``stop``, a :class:`dualarm._core.RunStop`), in
    the Python loop's words: a MuJoCo warning or error named here, any other stop as the core
    words it (None: it ran through)."""
    stop = res["stop"]
    if stop is None:
        return None
    if stop.kind == "warning":
        return warning_message(stop.index, stop.period, stop.t, stop.info)
    if stop.kind == "error":
        return error_message(stop.period, stop.t, stop.message)
    result: str | None = stop.message
    return result


def error_message(period: int, t: float, text: str) -> str:
    """The named stop of a MuJoCo error (``mju_error``; both loops)."""
    return (
        f"MuJoCo error in control period {period} (the physics step from t = {t:.6f} s): "
        + text.strip()
    )


def load_mjcf(path: str | PathLike[str]) -> mujoco.MjModel:
    """Compile the user's MJCF file; a :class:`ModelError` naming the file when it fails
    (:func:`dualarm.spatial.arms.compile_file`)."""
    from dualarm.spatial.arms import compile_file

    return compile_file(path, "MuJoCo MJCF file")[0]


class PadsReader:
    """The ``pads`` variant (the fidelity reference): tips pinned by ``connect`` s to sprung pads
    on the object. Owns its elements, its force reading (the pad force sensors), penetration
    (pad slides), constraint violation (the connects) and the stiff-connect rerun."""

    name = "pads"
    #: Whether the variant has connects whose softness the floor's stiff rerun measures.
    connect = True

    def __init__(self, el: Elements, obj: Object) -> None:
        # the grasp (the core's Object): whether the pads also pass a moment, and the rows of
        # F per contact
        self.rigid, self.task_dim = bool(obj.rigid), int(obj.task_dim)
        self.el = el
        self.eq_rows = np.zeros(0, dtype=int)
        self._fw = np.zeros(3)

    def scale_connect(self, m: mujoco.MjModel, factor: float) -> None:
        """Make the connects (welds, rigid grasp) ``1 / factor**2`` times stiffer in both
        parts of their softness: the ``solref`` time constant times ``factor`` (the reference
        spring, ``k ~ 1 / tau^2``) and the regularisation times ``factor**2``. MuJoCo solves
        ``(A + R) f = a_ref - a_0`` with ``R = (1 - d) / d * diagApprox``, ``d`` clamped at
        0.9999 (``mjMAXIMP``) whatever ``solimp`` asks, and ``diagApprox`` of a connect the sum
        of its two bodies' ``body_invweight0``; scaling those two bodies' entries scales ``R``
        (the pads' only constraints are the connects). Measured on ``paper_three_impedance``:
        the regularisation, not the spring, sets the pinned force's error (the force at rest
        0.25 % under the hard constraint's; the object angle's difference from the Rust plant
        2.44e-7, 6.1e-8, 1.5e-8 rad with ``R`` 1, 1/4, 1/16 times, 2.28e-7 with the time
        constant alone halved)."""
        grips = list(self.el.grips)
        m.eq_solref[grips, 0] *= factor
        bodies = sorted(
            {int(m.site_bodyid[m.eq_obj1id[g]]) for g in grips}
            | {int(m.site_bodyid[m.eq_obj2id[g]]) for g in grips}
        )
        m.body_invweight0[bodies, :] *= factor**2

    def after_reset(self, d: mujoco.MjData) -> None:
        """Find the connect rows of the constraint arrays."""
        self.eq_rows = np.nonzero(d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY)[0]

    def layout(self) -> dict[str, Any]:
        """The element indices the native loop reads (:func:`dualarm._core.mujoco_run`)."""
        out = {
            "variant": "pads",
            "pad_q": [int(x) for x in self.el.pad_q],
            "sens_adr": list(self.el.force_adr),
            "sens_site": list(self.el.pad_sites),
            "eq_rows": [int(x) for x in self.eq_rows],
        }
        if self.rigid:
            out["torque_adr"] = list(self.el.torque_adr)
        return out

    def forces(self, m: mujoco.MjModel, d: mujoco.MjData, out: np.ndarray) -> None:
        """Pad-to-object force per contact (world, N) from the pads' force sensors; rigid
        grasp also the moment (N m, about the pad site, i.e. the tip) from the torque
        sensors: ``[f1x, f1y, n1, f2x, f2y, n2]``."""
        fw, el = self._fw, self.el
        w = self.task_dim
        for i in range(len(el.force_adr)):
            sd = d.sensordata[el.force_adr[i] : el.force_adr[i] + 3]
            mujoco.mju_mulMatVec3(fw, d.site_xmat[el.pad_sites[i]], sd)
            out[w * i : w * i + 2] = -fw[:2]
            if self.rigid:
                td = d.sensordata[el.torque_adr[i] : el.torque_adr[i] + 3]
                mujoco.mju_mulMatVec3(fw, d.site_xmat[el.pad_sites[i]], td)
                out[w * i + 2] = -fw[2]

    def delta(self, m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        """Penetration per contact: the pad slide coordinates, m."""
        result: np.ndarray = d.qpos[self.el.pad_q].copy()
        return result

    def violation(self, m: mujoco.MjModel, d: mujoco.MjData) -> float:
        """Largest connect violation ``|efc_pos|``, m."""
        return float(np.max(np.abs(d.efc_pos[self.eq_rows]))) if len(self.eq_rows) else 0.0

    def finish(self, tr: dict[str, Any], scenario: Scenario) -> dict[str, Any]:
        """Extra trace fields of a finished run (none for pads)."""
        return {}


class ContactReader:
    """The ``contact`` variant (realism check): sphere fingertips on the box faces, MuJoCo's
    frictional soft contact. Owns its elements, its force reading (``mj_contactForce``), the
    penetration (``-dist``), and its events and realism fields."""

    name = "contact"
    connect = False

    def __init__(self, el: Elements, obj: Object) -> None:
        # a point contact per fingertip (the caller refuses a rigid grasp's obj)
        self.finger = el.fingers
        self._f6 = np.zeros(6)
        self._fw = np.zeros(3)

    def scale_connect(self, m: mujoco.MjModel, factor: float) -> None:
        raise ValueError("connect_scale applies to the pads variant only")

    def after_reset(self, d: mujoco.MjData) -> None:
        """Nothing to find."""

    def layout(self) -> dict[str, Any]:
        """The element indices the native loop reads (:func:`dualarm._core.mujoco_run`)."""
        return {"variant": "contact", "finger": list(self.finger)}

    def contacts(self, d: mujoco.MjData) -> Iterator[tuple[int, int, Any]]:
        """``(finger index, contact index, contact)`` for each MuJoCo contact of a finger."""
        for j in range(d.ncon):
            con = d.contact[j]
            for i, g in enumerate(self.finger):
                if g in (con.geom1, con.geom2):
                    yield i, j, con

    def forces(self, m: mujoco.MjModel, d: mujoco.MjData, out: np.ndarray) -> None:
        """Finger-to-object contact force per contact (world, N): ``frame^T f`` of
        ``mj_contactForce``, negated when the finger is geom2."""
        out[:] = 0.0
        for i, j, con in self.contacts(d):
            mujoco.mj_contactForce(m, d, j, self._f6)
            fw = self._fw
            mujoco.mju_mulMatTVec3(fw, con.frame, self._f6[:3])
            if con.geom2 == self.finger[i]:  # force on the finger: the object gets the opposite
                fw = -fw
            out[2 * i : 2 * i + 2] += fw[:2]

    def delta(self, m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
        """Penetration per contact ``-dist``, m (0 without contact)."""
        out = np.zeros(2)
        for i, _, con in self.contacts(d):
            out[i] = max(out[i], -con.dist)
        return out

    def violation(self, m: mujoco.MjModel, d: mujoco.MjData) -> float:
        """No connects: 0."""
        return 0.0

    def finish(self, tr: dict[str, Any], scenario: Scenario) -> dict[str, Any]:
        """``events`` (separations, slips) and the realism fields ``cone_use``, ``slip``."""
        return {"events": contact_events(tr, scenario), **contact_realism(tr, scenario.model)}


#: The MuJoCo variants by name.
READERS: dict[str, type[PadsReader] | type[ContactReader]] = {
    "pads": PadsReader,
    "contact": ContactReader,
}


class MujocoPlant:
    """MuJoCo model of a scenario, variant ``pads`` or ``contact``.

    ``model`` overrides the physical model the MJCF is generated from (tests use it to put a
    deliberately different model under the same controller); ``mjcf_file`` uses the user's own
    MJCF instead of a generated one (its timestep is replaced by ``dt / substeps``).
    ``substeps`` RK4 steps of MuJoCo per control period (torque held). ``connect_scale``
    multiplies the connects' ``solref`` time constant and its square their regularisation (the
    floor's stiff-connect rerun uses 0.5: a 4x stiffer connect; :meth:`PadsReader.scale_connect`).
    """

    def __init__(
        self,
        scenario: Scenario,
        variant: str = "pads",
        model: Model | None = None,
        substeps: int = 1,
        mjcf_file: str | PathLike[str] | None = None,
        connect_scale: float = 1.0,
    ) -> None:
        if variant not in mjcf.VARIANTS:
            raise ModelError(f"unknown MuJoCo variant {variant!r}; expected one of {mjcf.VARIANTS}")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps = {substeps}: must be an integer >= 1")
        self.scenario = scenario
        self.variant = variant
        self.substeps = int(substeps)
        phys = model if model is not None else scenario.model
        self.where = str(mjcf_file) if mjcf_file is not None else f"generated MJCF ({variant})"
        self.rigid = phys.object.rigid
        if self.rigid and variant != "pads":
            raise ModelError(f"{self.where}: the rigid grasp has the pads variant only")
        if mjcf_file is not None:
            self.m = load_mjcf(mjcf_file)
        else:
            self.m = mjcf.compile_model(phys, variant)[0]
        self.m.opt.timestep = scenario.dt / self.substeps
        self.split = can_split(self.m)
        self.d = mujoco.MjData(self.m)
        self.n = sum(a.n for a in phys.arms)
        #: every element the plant, its reader and the native loop use (named errors)
        self.el = Elements.of(self.m, phys, variant, self.where)
        self.qadr, self.vadr, self.acts = self.el.qadr, self.el.vadr, list(self.el.actuators)
        self.reader: PadsReader | ContactReader = READERS[variant](self.el, phys.object)
        if connect_scale != 1.0:
            self.reader.scale_connect(self.m, connect_scale)
        self._f4 = np.zeros(len(phys.arms) * phys.object.task_dim)
        self.reset()

    # -- state -----------------------------------------------------------------------------
    def reset(self, x: np.ndarray | None = None, v: np.ndarray | None = None) -> None:
        """Initial grasp (keyframe ``grasp``), at rest, zero torque; forces evaluated. With
        ``x = [q; phi]`` (and ``v = [q_dot; phi_dot]``, default 0) those joints are set
        instead (the pads keep the keyframe's; the connects pull any violation closed), as
        :meth:`dualarm.RustPlant.reset` does. Time resets to 0."""
        mujoco.mj_resetDataKeyframe(self.m, self.d, 0)
        if x is not None:
            x = np.asarray(x, dtype=float)
            v = np.zeros_like(x) if v is None else np.asarray(v, dtype=float)
            if x.shape != (self.n + 3,) or v.shape != (self.n + 3,):
                raise DimensionError(f"x, v: expected {self.n + 3} values, got {x.size}, {v.size}")
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
                raise NonFiniteError("x, v: non-finite value")
            self.d.qpos[self.qadr] = x
            self.d.qvel[self.vadr] = v
        self.d.ctrl[:] = 0.0
        self._wn = self.d.warning.number  # a live view
        self._warnings = self._wn.tobytes()
        self.steps_done = 0
        self.guard(mujoco.mj_forward)
        self.reader.after_reset(self.d)

    @property
    def t(self) -> float:
        """Simulated time, s."""
        return float(self.d.time)

    def x(self) -> np.ndarray:
        """``[q_1, q_2, phi]``."""
        result: np.ndarray = self.d.qpos[self.qadr]
        return result

    def v(self) -> np.ndarray:
        """``[q_dot_1, q_dot_2, phi_dot]``."""
        result: np.ndarray = self.d.qvel[self.vadr]
        return result

    def forces(self) -> np.ndarray:
        """Force the arm side exerts on the object at each contact, world frame: ``[f1x, f1y,
        f2x, f2y]`` (N), for a rigid grasp ``[f1x, f1y, n1, f2x, f2y, n2]`` (N, N m) (module
        doc; read by the variant)."""
        self.reader.forces(self.m, self.d, self._f4)
        return self._f4.copy()

    def delta(self) -> np.ndarray:
        """Penetration of each contact, m (contact: 0 without contact)."""
        return self.reader.delta(self.m, self.d)

    def violation(self) -> float:
        """Largest connect-constraint violation |efc_pos|, m (pads); 0 for contact."""
        return self.reader.violation(self.m, self.d)

    def state(self) -> dict[str, Any]:
        """The current state as :meth:`dualarm.RustPlant.state` gives it: ``t`` (s), ``x``,
        ``v``, ``F`` (on the object, world, N), ``delta`` (m), ``residual`` (the connect
        violation, m) and ``energy`` (kinetic + potential incl. the pad springs, J)."""
        mujoco.mj_energyPos(self.m, self.d)
        mujoco.mj_energyVel(self.m, self.d)
        return {
            "t": self.t,
            "x": self.x().copy(),
            "v": self.v().copy(),
            "F": self.forces(),
            "delta": np.asarray(self.delta(), dtype=float).copy(),
            "residual": float(self.violation()),
            "energy": float(self.d.energy[0] + self.d.energy[1]),
        }

    # -- stepping --------------------------------------------------------------------------
    def guard(self, fn: Callable[..., object], *args: object) -> None:
        """Call the MuJoCo function ``fn(m, d, *args)``; raise :class:`SimulationError` naming
        any warning it raised."""
        t_before = float(self.d.time)  # MuJoCo may reset the data on a warning
        try:
            fn(self.m, self.d, *args)
        except mujoco.FatalError as e:
            raise SimulationError(error_message(self.steps_done + 1, t_before, str(e))) from None
        if self._wn.tobytes() != self._warnings:
            self._raise_warning(t_before)

    def step(self, tau: np.ndarray) -> None:
        """Hold ``tau`` (stacked, N m) over one period (``substeps`` RK4 steps, the first one
        :func:`first_substep` when :func:`can_split`), then evaluate the sensor forces."""
        self.d.ctrl[self.acts] = tau
        for k in range(self.substeps):
            self.guard(first_substep if k == 0 and self.split else mujoco.mj_step)
        self.guard(mujoco.mj_forward)
        self.steps_done += 1

    def replay(self, tau: np.ndarray, loop: str | None = None) -> tuple[np.ndarray, str | None]:
        """Play the torque table ``tau`` (periods x joints, N m) open loop from the current
        state: each period records ``x = [q, phi]`` and then :meth:`step` s that row. Returns
        the rows read (up to and including a period that stopped) and why it stopped (a named
        MuJoCo warning or error; None when every period ran). ``loop`` as in
        :func:`run_mujoco`; both loops give the same rows bit for bit."""
        tau = np.ascontiguousarray(tau, dtype=float)
        if _resolve_loop(loop) == "native":
            res = _core.mujoco_replay(
                self.m, self.d, self.native_layout(), tau, self.substeps, self.split
            )
            failure = native_failure(res)
            self.steps_done += len(res["x"]) - (failure is not None)
            return res["x"], failure
        xs = np.zeros((len(tau), self.n + 3))
        for k in range(len(tau)):
            xs[k] = self.x()
            try:
                self.step(tau[k])
            except SimulationError as e:
                return xs[: k + 1], str(e)
        return xs, None

    def period(self, ctrl: Controller, k: int, tau: np.ndarray) -> tuple[bool, str | None]:
        """Control period ``k`` of the reference loop: ``ctrl`` (a :class:`dualarm.Controller`)
        on the current state and sensors, torques into ``tau``; the core runner's divergence
        test; then the torque held over the physics substeps. Returns
        whether the controller produced this period's row, and why the run must stop (None to
        go on)."""
        t = self.t
        try:
            ctrl.step_into(t, self.x(), self.v(), self.forces(), tau)
        except DualArmError as e:
            return False, f"controller at t = {t:.4f} s: {e}"
        if ctrl.diverged():
            return True, f"diverged at t = {t:.4f} s"
        try:
            self.step(tau)
        except SimulationError as e:
            return True, str(e)
        return True, None

    def _raise_warning(self, t: float) -> None:
        before = np.frombuffer(self._warnings, dtype=self._wn.dtype)
        i = int(np.nonzero(self._wn > before)[0][0])
        self._warnings = self._wn.tobytes()
        raise SimulationError(
            warning_message(i, self.steps_done + 1, t, int(self.d.warning[i].lastinfo))
        )

    def native_layout(self) -> dict[str, Any]:
        """What :func:`dualarm._core.mujoco_run` reads and writes: the joints' ``qpos``/``qvel``
        addresses (arms, then object x, y, theta), the motors, and the variant's elements."""
        return {
            "qadr": [int(x) for x in self.qadr],
            "vadr": [int(x) for x in self.vadr],
            "acts": [int(x) for x in self.acts],
            **self.reader.layout(),
        }


def run_mujoco(
    scenario: Scenario,
    variant: str = "pads",
    controller: Any = None,
    model: Model | None = None,
    substeps: int = 1,
    mjcf_file: str | PathLike[str] | None = None,
    connect_scale: float = 1.0,
    loop: str | None = None,
) -> Trace:
    """Run ``scenario`` with its Rust controller, or with ``controller`` (yours: a class
    constructed with the scenario, or an instance, with ``step(t, x, v, F) -> tau``;
    :mod:`dualarm.controllers`), on MuJoCo.

    ``loop``: ``"native"`` (the run in Rust, GIL released: threads run in parallel) or
    ``"python"`` (this module's reference loop); None: :func:`default_loop`. Both give the same
    trace bit for bit.

    Returns the trace with the fields of :func:`dualarm.simulate` (``delta`` from the plant,
    ``residual`` the connect violation in m) plus ``failure``, ``plant`` and ``loop_s`` (thread
    CPU time of the stepping loop alone, s). A run that diverges (the Rust runner's thresholds,
    checked every period), hits a MuJoCo warning or error, or gets a controller error stops
    early with ``failure`` set; the rows recorded so far are kept. A Python exception raised
    inside the run (Ctrl-C in your controller, a MuJoCo callback of yours) propagates.
    """
    loop = _resolve_loop(loop)
    scenario = as_scenario(scenario)
    plant = MujocoPlant(
        scenario,
        variant,
        model=model,
        substeps=substeps,
        mjcf_file=mjcf_file,
        connect_scale=connect_scale,
    )
    from dualarm.controllers import core_controller, with_user_diagnostics

    # the reference loop reads the controller's own record; the native loop records its own
    ctrl = core_controller(scenario, controller, record=loop == "python")
    steps = scenario.steps
    t_loop = time.thread_time()
    if loop == "native":  # the core's loop (dualarm_core::run) on the MuJoCo plant
        out = _core.mujoco_run(
            ctrl, plant.m, plant.d, plant.native_layout(), steps, plant.substeps, plant.split
        )
        out["failure"] = native_failure(out)
        del out["stop"]
    else:  # the reference loop the native one is tested against, bit for bit
        tau = np.zeros(plant.n)
        delta_l, resid_l = [], []
        failure = None
        rows = 0
        for k in range(steps):
            delta_l.append(plant.delta())
            resid_l.append(plant.violation())
            recorded, failure = plant.period(ctrl, k, tau)
            rows = k + 1 if recorded else k
            if failure:
                break
        nh = len(scenario.model.arms)
        delta = np.array(delta_l).reshape(len(delta_l), nh)
        resid = np.array(resid_l)
        tr = ctrl.trace()
        rows = min(rows, len(tr["t"]))
        out = {k: (v[:rows] if isinstance(v, np.ndarray) else v) for k, v in tr.items()}
        out.pop("aux", None)
        out["delta"] = np.ascontiguousarray(delta[:rows]).reshape(rows, nh)
        out["residual"] = np.ascontiguousarray(resid[:rows])
        out["failure"] = failure
    t_loop = time.thread_time() - t_loop
    out["plant"] = f"mujoco-{variant}"
    out["loop_s"] = t_loop
    with_user_diagnostics(out, ctrl)
    out.update(plant.reader.finish(out, scenario))
    return Trace(out)


def inward_normals(model: Model, theta: float | np.ndarray) -> np.ndarray:
    """Inward unit normals of the contacts (world) at orientations ``theta`` (array, rad),
    shape ``(contacts, N, 2)``, from the Rust object model
    (:meth:`dualarm.Object.contact_normals`)."""
    th = np.atleast_1d(np.asarray(theta, dtype=float))
    nh = len(model.arms)
    nu = np.array([model.object.contact_normals(float(x)) for x in th]).reshape(len(th), nh, 2)
    return nu.transpose(1, 0, 2)


def contact_realism(tr: dict[str, Any], model: Model) -> dict[str, np.ndarray]:
    """Per contact and period, what the realism check needs to explain its gap: ``cone_use``
    ``|f_t| / (mu f_n)`` of the force on the object (``mu = mjcf.FRICTION``; for the Rust plant,
    whose tips are pinned, the friction it would need; inf without compression) and ``slip``,
    the tip's tangential position on the object face relative to its initial one (m; 0 for a
    pinned tip). Tips from the Rust forward kinematics."""
    n = len(tr["t"])
    cone = np.zeros((n, 2))
    slip = np.zeros((n, 2))
    if n == 0:
        return {"cone_use": cone, "slip": slip}
    th = tr["phi"][:, 2]
    nu = inward_normals(model, th)
    tang = np.stack([-nu[..., 1], nu[..., 0]], axis=-1)
    o = 0
    for i, arm in enumerate(model.arms):
        f = tr["F"][:, 2 * i : 2 * i + 2]
        fn = np.sum(f * nu[i], axis=1)
        ft = np.sum(f * tang[i], axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            cone[:, i] = np.where(fn > 0, np.abs(ft) / (mjcf.FRICTION * fn), np.inf)
        tips = np.array([arm.tip(q)[:2] for q in tr["q"][:, o : o + arm.n]])
        rel = np.sum((tips - tr["phi"][:, :2]) * tang[i], axis=1)
        slip[:, i] = rel - rel[0]
        o += arm.n
    return {"cone_use": cone, "slip": slip}


def contact_events(
    tr: dict[str, Any], scenario: Scenario, slip_ratio: float = 0.99
) -> list[dict[str, Any]]:
    """Separation and slip events of a contact-variant trace: a contact whose penetration is
    0 (no MuJoCo contact) starts a separation; one whose tangential force reaches
    ``slip_ratio`` of the friction cone (``mu = mjcf.FRICTION``) starts a slip. Each event has
    ``kind, contact, t_start, t_end`` (s)."""
    events: list[dict[str, Any]] = []
    t = tr["t"]
    if len(t) == 0:
        return events
    normals = inward_normals(scenario.model, tr["phi"][:, 2])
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
