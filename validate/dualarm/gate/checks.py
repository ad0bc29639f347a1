"""Checks with budgets and severities, and the budget file ``tolerances.json``.

A check holds its value, its budget (already scaled by ``DUALARM_TOL_SCALE`` or
``--tol-scale``) and a severity: ``pass`` (value <= budget), ``warn`` (<= 2 x budget) or
``fail`` (beyond, or not finite). Reports print the value next to the budget.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dualarm.paths import TOLERANCES_FILE  # noqa: E402


def tol_scale(override: float | None = None) -> float:
    """The budget scale: ``override`` if given, else ``$DUALARM_TOL_SCALE``, else 1."""
    if override is not None:
        s = float(override)
    else:
        raw = os.environ.get("DUALARM_TOL_SCALE", "1")
        try:
            s = float(raw)
        except ValueError as e:
            raise ValueError(f"DUALARM_TOL_SCALE = {raw!r}: not a number") from e
    if not (s > 0 and math.isfinite(s)):
        raise ValueError(f"tolerance scale = {s}: must be a positive finite number")
    return s


def load_tolerances(path: Path = TOLERANCES_FILE) -> dict[str, Any]:
    """The budget file as a dict; an unknown key or a wrong type is a
    :class:`dualarm.ValidationError` naming file, JSON path and the nearest valid key."""
    from dualarm.inputs import read_json
    from dualarm.schemas import TOLERANCES, check

    doc = read_json(Path(path), "tolerance file")
    check(doc, TOLERANCES, str(path))
    result: dict[str, Any] = doc
    return result


@dataclass
class Check:
    """One validation check: ``value`` against ``budget`` (same unit).

    ``kind = "max"`` (default): pass when ``value <= budget``, warn up to ``2 x budget``.
    ``kind = "min"``: pass when ``value >= budget``, warn down to ``budget / 2``.
    ``gate = False`` marks a realism check (contact variant): reported with its severity but
    not counted by the exit code.

    ``na`` (a reason) marks a check that does not apply to this scenario (a claim of null
    motion when ``kappa = 0`` or ``r = 0``, a window the run never reaches): it could not fail
    on any outcome, so it is severity ``na`` (*not applicable*), counted apart from the passes
    everywhere and never a pass.
    """

    name: str
    level: str
    value: float
    budget: float
    unit: str = ""
    scenario: str = ""
    detail: str = ""
    kind: str = "max"
    gate: bool = True
    #: The measured floor behind the budget (:mod:`dualarm.gate.floor`), if any.
    floor: dict[str, Any] | None = None
    #: Model parameters that explain a difference, best first (L1: the compiled model's
    #: parameters that differ from the model file).
    suspects: list[Any] | None = None
    #: Why the check does not apply ("" when it does).
    na: str = ""
    severity: str = field(init=False)

    def __post_init__(self) -> None:
        v = float(self.value)
        b = float(self.budget)
        if self.kind not in ("max", "min"):
            raise ValueError(f"check {self.name}: kind = {self.kind!r}: expected max or min")
        if self.na:
            self.severity = "na"
        elif not math.isfinite(v):
            self.severity = "fail"
        elif self.kind == "max":
            self.severity = "pass" if v <= b else "warn" if v <= 2.0 * b else "fail"
        elif self.kind == "min":
            lo = b / 2.0 if b > 0 else 2.0 * b
            self.severity = "pass" if v >= b else "warn" if v >= lo else "fail"

    @classmethod
    def not_applicable(
        cls,
        name: str,
        level: str,
        budget: float,
        unit: str,
        scenario: str,
        reason: str,
        kind: str = "max",
        gate: bool = True,
    ) -> Check:
        """A check that does not apply, with the ``reason`` (value NaN, severity ``na``)."""
        return cls(name, level, float("nan"), budget, unit, scenario, reason, kind, gate, na=reason)

    @property
    def gating_failure(self) -> bool:
        """Whether this check fails the run (exit code 1)."""
        return self.gate and self.severity == "fail"

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict (non-finite values as strings)."""
        d = asdict(self)
        if not math.isfinite(float(self.value)):
            d["value"] = str(self.value)
        return d


def nan_max(*values: float) -> float:
    """The largest of ``values``, NaN if any is NaN (Python's ``max(0.0, nan)`` is 0.0: a
    difference that became NaN would pass). Every running worst-case reduction of a check uses
    it, so that NaN or inf reaching a check makes it fail (:class:`Check` fails a non-finite
    value, and its row prints it)."""
    a = np.asarray(values, dtype=float)
    return float(a.max()) if a.size else math.nan


def scaled(budget: float, scale: float, kind: str = "max") -> float:
    """A budget under ``--tol-scale``, looser for ``scale > 1``: a ``max`` bound times
    ``scale``; a positive ``min`` bound over it; a negative ``min`` bound (a small loss
    allowed) times it. The one place the scale is applied."""
    if kind == "max" or budget < 0:
        return budget * scale
    return budget / scale


#: Severities in the order every output lists them.
SEVERITIES = ("pass", "warn", "fail", "na")


def ratio(c: Check | dict[str, Any]) -> float:
    """How much of its budget a check uses, 1 at the boundary, above 1 beyond it: ``value /
    budget`` for a ``max`` check, ``budget / value`` for a ``min`` check with a positive
    budget, and ``value / budget`` (both negative) for a ``min`` check with a negative one
    (a lower bound below zero: ``-5e-3`` allows a small loss). ``nan`` for a check that does
    not apply or a non-finite value; never ``inf`` for a check that passed. Takes a
    :class:`Check` or its JSON dict."""

    def get(k: str) -> Any:
        return c[k] if isinstance(c, dict) else getattr(c, k)

    value = get("value")
    v = float(value) if not isinstance(value, str) else math.nan
    b = float(get("budget"))
    if get("severity") == "na" or not math.isfinite(v):
        return math.nan
    if get("kind") == "min":
        if b > 0:
            return b / v if v > 0 else math.inf
        if b < 0:
            return v / b if v < 0 else 0.0
        return 0.0 if v > 0 else (1.0 if v == 0 else math.inf)
    if b > 0:
        return v / b
    return 0.0 if v == 0 else math.inf


def unit_text(unit: str) -> str:
    """A check's unit as every output prints it after a number: ``" m"``, ``" (ratio)"`` for
    the dimensionless ``"1"``, nothing for no unit."""
    return "" if not unit else " (ratio)" if unit == "1" else f" {unit}"


def suspect_estimate(sp: dict[str, Any]) -> str:
    """A suspect's values as every output shows them: ``MuJoCo 2.02 kg vs model 2 kg
    (+1.00 %)``."""
    u = sp["unit"]
    return (
        f"MuJoCo {sp['mujoco']:.6g} {u} vs model {sp['model']:.6g} {u} "
        f"({sp['relative'] * 100:+.2f} %)"
    )


def summary(checks: list[Any]) -> dict[str, Any]:
    """The run's verdict and its counts, in the one vocabulary of console, HTML, JSON, JUnit
    and Markdown: ``verdict`` (``pass`` unless a gating check fails), ``gate`` (pass / warn /
    fail counts of the gating checks) and ``realism`` (the same counts of the realism checks,
    which never change the verdict). Takes :class:`Check` objects or their JSON dicts."""

    def get(c: Check | dict[str, Any], k: str) -> Any:
        return c[k] if isinstance(c, dict) else getattr(c, k)

    out: dict[str, Any] = {}
    for group, gate in (("gate", True), ("realism", False)):
        sev = [get(c, "severity") for c in checks if get(c, "gate") is gate]
        out[group] = {k: sev.count(k) for k in SEVERITIES}
    out["verdict"] = "fail" if out["gate"]["fail"] else "pass"
    return out


def summary_line(s: dict[str, Any]) -> str:
    """The summary as one line: ``PASS: gate 104 pass, 2 warn, 0 fail; realism (not gating)
    3 pass, 0 warn, 7 fail``."""
    g, r = s["gate"], s["realism"]

    def counts(c: dict[str, Any]) -> str:
        na = f", {c['na']} not applicable" if c.get("na") else ""
        return f"{c['pass']} pass, {c['warn']} warn, {c['fail']} fail{na}"

    line = f"{s['verdict'].upper()}: gate {counts(g)}"
    if sum(r.values()):
        line += f"; realism (not gating) {counts(r)}"
    return line


def print_checks(checks: list[Check]) -> None:
    """One line per check: severity, name, value against its budget (or why it does not
    apply), the names aligned; a line naming the scenario (or scene) before its checks."""
    width = max(len(c.name) for c in checks)
    where = ""
    for c in checks:
        if c.scenario and c.scenario != where:
            where = c.scenario
            print(f"{where}:")
        if c.severity == "na":
            print(f"N/A   {c.name:<{width}} {c.na}")
        else:
            cmp = ">=" if c.kind == "min" else "<="
            value, budget = _apart(c.value, c.budget)
            print(f"{c.severity.upper():<5} {c.name:<{width}} {value} {cmp} {budget}")
            if c.severity in ("warn", "fail") and c.detail:
                print(f"{'':<6}{c.detail}")


def _apart(value: float, budget: float) -> tuple[str, str]:
    """``value`` and ``budget`` printed with the digits that tell them apart (three, more
    where three would print a ratio of 0.999986 as ``1.00e+00 >= 1e+00``)."""
    for digits in range(2, 17):
        v, b = f"{value:.{digits}e}", f"{budget:.{digits}e}"
        if v != b or value == budget:
            return v, (f"{budget:.0e}" if digits == 2 else b)
    return repr(value), repr(budget)
