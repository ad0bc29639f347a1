"""dualarm: cooperative control of two redundant planar arms holding one object.

The analytic model, both controllers of the paper (RAC, eq. 12; impedance, eq. 17) and the
closed-chain reference simulator are in Rust (``dualarm._core``); this package adds the MuJoCo
model generator (:mod:`dualarm.mjcf`), the MuJoCo plant, the comparison harness and reports.

Units are SI; frames are the world plane unless a name says otherwise; ``F`` is always the force
the arms apply on the object.
"""

from dualarm._core import Arm, Model, Object, __version__, load_model, model_from_json
from dualarm.errors import (
    DimensionError,
    DualArmError,
    ModelError,
    NonFiniteError,
    SimulationError,
    UnreachableError,
    ValidationError,
)

__all__ = [
    "Arm",
    "DimensionError",
    "DualArmError",
    "Model",
    "ModelError",
    "NonFiniteError",
    "Object",
    "SimulationError",
    "UnreachableError",
    "ValidationError",
    "__version__",
    "load_model",
    "model_from_json",
]
