"""dualarm: cooperative control of two redundant planar arms holding one object.

The analytic model, both controllers of the paper (RAC, eq. 12; impedance, eq. 17) and the
closed-chain reference simulator are in Rust (``dualarm._core``); this package adds the MuJoCo
model generator (:mod:`dualarm.reference.mjcf`), the MuJoCo plant, the comparison harness and
reports.

Units are SI; frames are the world plane unless a name says otherwise; ``F`` is always the force
the arms apply on the object.
"""

from pathlib import Path
from typing import Any

from dualarm._core import (
    Arm,
    Controller,
    Model,
    Object,
    RustPlant,
    Scenario,
    __version__,
    load_model,
    load_scenario,
    model_from_json,
    scenario_from_json,
    simulate_trace,
)
from dualarm.controllers import as_scenario, include_dir, load_controller
from dualarm.errors import (
    DimensionError,
    DualArmError,
    InputError,
    ModelError,
    NonFiniteError,
    RangeError,
    SimulationError,
    UnreachableError,
    ValidationError,
)
from dualarm.outputs import trace


def _controller(kind: str, scenario: "Scenario | str | Path", record: bool) -> Controller:
    s = as_scenario(scenario)
    if s.controller_kind != kind:
        raise ModelError(
            f"{s.file}: controller.type = {s.controller_kind!r}: expected {kind!r} for "
            f"dualarm.{'Rac' if kind == 'rac' else 'Impedance'}"
        )
    return Controller(s, record)


def Rac(scenario: "Scenario | str | Path", record: bool = False) -> Controller:  # noqa: N802 (a class-like factory)
    """The RAC controller (eq. 12) of a RAC scenario (object or file path)."""
    return _controller("rac", scenario, record)


def Impedance(scenario: "Scenario | str | Path", record: bool = False) -> Controller:  # noqa: N802
    """The impedance controller (eq. 17) of an impedance scenario (object or file path)."""
    return _controller("impedance", scenario, record)


TRACE_FIELDS = trace.TRACE_FIELDS
Trace = trace.Trace


def simulate(
    scenario: "Scenario | str | Path", plant_model: "Model | None" = None, controller: Any = None
) -> "Trace":
    """Run a scenario (object or file path) on the Rust closed-chain plant (of
    ``plant_model`` when given: the controller keeps the scenario's model), with the
    scenario's controller or ``controller``: your own (a class constructed with the scenario,
    or an instance, with ``step(t, x, v, F) -> tau``; :mod:`dualarm.controllers`).

    Returns the :class:`Trace` (a dict of numpy arrays with names and units), one row per
    control period (1 ms in the paper
    scenarios): ``t`` (s), ``q, qd, tau`` (both arms stacked; rad, rad/s, N m), ``phi,
    phi_dot`` (object pose and rate), ``F`` (sensor forces on the object, world, N), ``V_I,
    V_Id`` (internal force, N), ``delta`` (penetrations, m), ``e`` (pose error), ``n_dot,
    n_dot_d`` (null velocities), ``w`` (manipulability, m^2), ``fallback`` (0/1 per arm),
    ``residual`` (constraint residual, m), and ``failure`` (None, or why it stopped early).
    """
    s = as_scenario(scenario)
    if controller is None:
        return Trace(simulate_trace(s, plant_model))
    from dualarm.controllers import Library, instance, with_user_diagnostics

    if isinstance(controller, Library):  # in this process, no Python per period
        from dualarm._core import simulate_compiled

        return Trace(simulate_compiled(s, controller.core, plant_model))
    obj = instance(controller, s)
    return Trace(with_user_diagnostics(simulate_trace(s, plant_model, obj), obj))


def __getattr__(name: str) -> Any:
    """``dualarm.MujocoPlant`` and ``dualarm.load_arm`` without importing MuJoCo on ``import
    dualarm``."""
    if name == "load_arm":
        from dualarm.spatial.arms import load_arm

        return load_arm
    if name == "MujocoPlant":
        from dualarm.reference.mujoco_plant import MujocoPlant

        return MujocoPlant
    raise AttributeError(f"module 'dualarm' has no attribute {name!r}")


__all__ = [
    "include_dir",
    "load_controller",
    "Arm",
    "Controller",
    "Impedance",
    "Rac",
    "RustPlant",
    "MujocoPlant",
    "load_arm",
    "Scenario",
    "TRACE_FIELDS",
    "Trace",
    "as_scenario",
    "load_scenario",
    "scenario_from_json",
    "simulate",
    "DimensionError",
    "DualArmError",
    "InputError",
    "Model",
    "ModelError",
    "NonFiniteError",
    "Object",
    "RangeError",
    "SimulationError",
    "UnreachableError",
    "ValidationError",
    "__version__",
    "load_model",
    "model_from_json",
]
