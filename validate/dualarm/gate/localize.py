"""Which model parameter explains a Rust-vs-MuJoCo difference (the ``suspects`` of a report).

Every number of the model file is a parameter (:func:`parameters`): per arm and link the mass,
length and inertia, the base position and angle; the object's mass, inertia and
``half_length``; ``K_stiff``, ``D_stiff``, the pad mass and ``delta_0``; for a rigid grasp also
``K_shear``, ``D_shear``, ``K_rot``, ``D_rot`` and the pad inertia. For a failing L2 or L3
comparison, the Rust plant is rerun with one parameter changed at a time (the controller keeps
the model file: only the plant changes, as when the MJCF is the one that is off), which gives
finite-difference sensitivities ``S_j`` of the compared signals, each divided by its budget.
The difference ``r = (MuJoCo - Rust) / budget`` is fitted by each column alone,
``alpha_j = S_j . r / S_j . S_j``; parameters are ranked by the fraction of ``|r|^2`` they
explain, and each comes with its estimated MuJoCo value ``p_j + alpha_j``. L1 names its
suspects directly from the compiled model (:func:`dualarm.levels.static.parameter_suspects`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dualarm._core import Model, Scenario


from dataclasses import dataclass
from typing import Any

import numpy as np

from dualarm.gate.floor import Signal

#: Relative step of the finite differences (of each parameter's scale).
STEP = 1e-3
#: Rows kept of a trace (every ``STRIDE``-th) for the fit.
STRIDE = 10


@dataclass(frozen=True)
class Param:
    """One number of the model file: label, JSON path, value, unit, scale (the step unit:
    ``max(|value|, floor)``, so that zero-valued positions and angles move too)."""

    label: str
    path: tuple[Any, ...]
    value: float
    unit: str
    scale: float


def parameters(model: Model) -> list[Param]:
    """Every parameter of the model file (module doc)."""
    out = []
    for i, arm in enumerate(model.arms):
        for k in range(arm.n):
            link = f"arm {i + 1} link {k + 1}"
            out.append(Param(f"{link} mass", ("arms", i, "masses", k), arm.masses[k], "kg", 0))
            out.append(Param(f"{link} length", ("arms", i, "lengths", k), arm.lengths[k], "m", 0))
            out.append(
                Param(f"{link} inertia", ("arms", i, "inertias", k), arm.inertias[k], "kg m^2", 0)
            )
        for k, ax in enumerate("xy"):
            out.append(Param(f"arm {i + 1} base {ax}", ("arms", i, "base", k), arm.base[k], "m", 0))
        out.append(
            Param(f"arm {i + 1} base angle", ("arms", i, "base_angle"), arm.base_angle, "rad", 0)
        )
    o, c = model.object, model.contact
    out += [
        Param("object mass", ("object", "mass"), o.mass, "kg", 0),
        Param("object inertia", ("object", "inertia"), o.inertia, "kg m^2", 0),
        Param("object half_length", ("object", "half_length"), o.half_length, "m", 0),
        Param("K_stiff", ("contact", "K_stiff"), c["K_stiff"], "N/m", 0),
        Param("D_stiff", ("contact", "D_stiff"), c["D_stiff"], "N s/m", 0),
        Param("pad mass", ("contact", "pad_mass"), c["pad_mass"], "kg", 0),
        Param("delta_0", ("grasp", "delta_0"), model.grasp["delta_0"], "m", 0),
    ]
    if o.rigid:  # the rigid grasp's own springs and pads (a point grasp has none)
        out += [
            Param("K_shear", ("contact", "K_shear"), c["K_shear"], "N/m", 0),
            Param("D_shear", ("contact", "D_shear"), c["D_shear"], "N s/m", 0),
            Param("K_rot", ("contact", "K_rot"), c["K_rot"], "N m/rad", 0),
            Param("D_rot", ("contact", "D_rot"), c["D_rot"], "N m s/rad", 0),
            Param("pad inertia", ("contact", "pad_inertia"), c["pad_inertia"], "kg m^2", 0),
        ]
    floors = {"m": 0.1, "rad": 0.1}
    return [
        Param(p.label, p.path, float(p.value), p.unit, max(abs(p.value), floors.get(p.unit, 0)))
        for p in out
    ]


def perturbed(model: Model, p: Param, delta: float, file: str = "<perturbed>") -> Model:
    """``model`` with parameter ``p`` moved by ``delta`` (its unit): every other number as it
    was (:meth:`dualarm.Model.with_value`, a typed call into the core)."""
    return model.with_value(p.path, p.value + delta, file)


def _vector(
    a: dict[str, Any], b: dict[str, Any], sigs: list[Signal], budgets: dict[str, float]
) -> np.ndarray:
    """``(b - a) / budget`` of every signal over common rows (every STRIDE-th), flattened."""
    n = min(len(a["t"]), len(b["t"]))
    parts = []
    for sig in sigs:
        rows = slice(0, n, STRIDE)
        mask = a["t"][rows] >= sig.t_from - 1e-12
        da, db = a[sig.key][rows][mask], b[sig.key][rows][mask]
        if sig.cols is not None:
            da, db = da[:, sig.cols], db[:, sig.cols]
        parts.append(((db - da) / budgets[sig.label]).ravel())
    return np.concatenate(parts) if parts else np.zeros(0)


def rank(
    r: np.ndarray, columns: dict[str, np.ndarray], params: list[Param], top: int = 5
) -> list[dict[str, Any]]:
    """Single-parameter fits of ``r`` by each sensitivity column, best explanation first:
    ``{parameter, mujoco, model, unit, relative, explained}``."""
    rr = float(r @ r)
    out: list[dict[str, Any]] = []
    for p in params:
        s = columns.get(p.label)
        if s is None or len(s) != len(r):
            continue
        ss = float(s @ s)
        if not (ss > 0 and rr > 0 and np.isfinite(ss)):
            continue
        alpha = float(s @ r) / ss
        explained = 1.0 - float((r - alpha * s) @ (r - alpha * s)) / rr
        est = p.value + alpha * p.scale
        rel = (est - p.value) / abs(p.value) if p.value != 0 else float("inf")
        out.append(
            {
                "parameter": p.label,
                "mujoco": est,
                "model": p.value,
                "unit": p.unit,
                "relative": rel,
                "explained": explained,
            }
        )
    out.sort(key=lambda d: -float(d["explained"]))
    return out[:top]


def suspects(
    s: Scenario,
    rust: dict[str, Any],
    mujoco: dict[str, Any],
    sigs: list[Signal],
    budgets: dict[str, float],
    rerun: Callable[[Model], Any],
) -> list[dict[str, Any]]:
    """Ranked suspects of a Rust-vs-MuJoCo difference (``budgets``: signal label -> budget);
    ``rerun(plant_model)`` reruns the Rust side of the comparison on another plant model."""
    params = parameters(s.model)
    r = _vector(rust, mujoco, sigs, budgets)
    cols = {}
    for p in params:
        tr = rerun(perturbed(s.model, p, STEP * p.scale))
        if tr.get("failure"):
            continue
        cols[p.label] = _vector(rust, tr, sigs, budgets) / STEP
    return rank(r, cols, params)


def attach_suspects(
    checks: list[Any],
    sigs: list[Signal],
    s: Scenario,
    runs: dict[str, Any],
    rerun: Callable[[Model], Any],
) -> None:
    """Give every failing floor check of ``checks`` (one per signal of ``sigs``, in order)
    the suspects of its comparison ``runs``; nothing when none fails or the Rust run failed."""
    failing = [c for c in checks if c.severity == "fail" and c.floor is not None]
    if not failing or runs["rust"].get("failure"):
        return
    budgets = {sig.label: c.budget for sig, c in zip(sigs, checks, strict=False)}
    ranked = suspects(s, runs["rust"], runs["mujoco"], sigs, budgets, rerun)
    for c in failing:
        c.suspects = ranked
