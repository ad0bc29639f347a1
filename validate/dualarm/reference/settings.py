"""How MuJoCo runs as the reference: one typed value, read once from the budget file's
``reference`` block (the substeps the floors were measured at belong with the budgets)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class RunSettings:
    """The MuJoCo reference's run settings: ``substeps`` RK4 steps per control period (the
    torque held, the sensors read at the control rate); the floor's stiff-connect rerun
    multiplies the connects' ``solref`` time constant by ``connect_factor``; a reference not
    converged at ``substeps`` is refined by doubling, up to ``max_substeps``."""

    substeps: int
    connect_factor: float
    max_substeps: int

    @classmethod
    def from_budgets(cls, tol: dict[str, Any]) -> RunSettings:
        """The settings of a loaded budget file (:func:`dualarm.gate.checks.load_tolerances`)."""
        ref = tol["reference"]
        sub = int(ref["substeps"])
        return cls(sub, float(ref["connect_factor"]), int(ref.get("max_substeps", sub)))

    @classmethod
    def load(cls) -> RunSettings:
        """The settings of the shipped budget file."""
        from dualarm.gate.checks import load_tolerances

        return cls.from_budgets(load_tolerances())
