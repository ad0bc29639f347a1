"""Level L4: the paper's claims, on every trace, as relative statements where they are.

- final pose error at ``t_end`` (m, rad);
- ``V_I`` within 1 %: ``max |V_I - V_Id| / V_Id`` after ``V_I_settle_time``, and at ``t_end``;
- contact kept: the smallest penetration ``delta`` stays above ``min_delta``;
- null motion raises manipulability: each arm's ``w_end`` against the same scenario with
  ``kappa = 0`` (derived in code, :meth:`dualarm.Scenario.with_kappa`), relative:
  ``min_i (w_end,i / w_end,i(kappa = 0) - 1)``; the absolute gain ``w_end / w_0 - 1`` is a claim
  of the paper's own scenario only (``w_gain_min`` in its budgets), since it mixes in the
  object's path;
- null velocity tracking: ``max |n_dot - n_dot_d| / max |n_dot_d|`` after ``null_from``.

A claim that cannot fail on the run is *not applicable* (severity ``na``, with the reason;
never a pass): a run shorter than its window (``V_I_settle_time``, ``null_from``), the claims of
null motion when there is none (``kappa = 0``: the run would be compared with itself; ``r = 0``:
no null space) or when a controller of your own makes no such claim.

"Beats" means beats by more than the comparison's noise: the budget of ``null motion beats
kappa = 0`` is at least ``k x floor``, the floor being the step-halving change of ``w_end`` on
the same plant (the run's own, taken for its twin too: ``2 x`` that), ``k`` the L3 factor. A
budget below zero (the rigid grasp's ``-5e-3``) is a different claim, that the null motion
does not lower the manipulability, and is named so (``null motion keeps w vs kappa = 0``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dualarm.gate.checks import Check, scaled


def budgets(l4: dict[str, Any], name: str, rigid: bool, user: bool = False) -> dict[str, Any]:
    """The L4 budgets of scenario ``name``: its own entry in ``tolerances.json``'s ``L4`` (not
    for your controller), else ``default_rigid`` for a rigid-grasp model, else ``default``."""
    fallback = l4["default_rigid"] if rigid else l4["default"]
    result: dict[str, Any] = fallback if user else l4.get(name, fallback)
    return result


def v_i_error(
    tr: dict[str, Any], half_length: float = 1.0, moments: Sequence[bool] | None = None
) -> np.ndarray:
    """Per period, the largest internal-force error relative to the compression setpoint:
    ``max_c |V_I,c - V_Id,c| / s_c`` with ``s_c = |V_Id,0|`` for a force (a compression, a
    shear) and ``|V_Id,0| a`` for a moment (the moment the compression makes at a contact's
    distance ``a``). ``moments`` says which components are moments (the object's
    ``internal_names``: bending, torsion); None: the pair's rigid layout, the third
    (bending). For a point grasp of two arms ``|V_I - V_Id| / V_Id``."""
    vi = np.asarray(tr["V_I"]).reshape(len(tr["t"]), -1)
    vd = np.asarray(tr["V_Id"]).reshape(len(tr["t"]), -1)
    ref = np.maximum(np.abs(vd[:, 0]), 1e-12)
    rel = np.abs(vi[:, 0] - vd[:, 0]) / ref
    for c in range(1, vi.shape[1]):
        moment = c == 2 if moments is None else moments[c]
        s = ref * (half_length if moment else 1.0)
        rel = np.maximum(rel, np.abs(vi[:, c] - vd[:, c]) / s)
    result: np.ndarray = rel
    return result


def w_noise(tr: dict[str, Any], tr_half: dict[str, Any] | None) -> float:
    """The relative step-halving change of ``w_end``, ``max_i |w_end,i - w_end,i(half)| /
    w_end,i``: the noise of a comparison of ``w_end`` on this plant; NaN when either run did
    not complete (then "beats" has no margin to stand on, and the check fails)."""
    if tr_half is None:
        return float("nan")
    done = not (tr.get("failure") or tr_half.get("failure"))
    if not done or len(tr["t"]) == 0 or len(tr_half["t"]) != len(tr["t"]):
        return float("nan")
    w, wh = np.asarray(tr["w"][-1]), np.asarray(tr_half["w"][-1])
    return float(np.max(np.abs(w - wh) / np.abs(w)))


def l4_checks(
    name: str,
    plant: str,
    tr: dict[str, Any],
    no_null: dict[str, Any] | None,
    budgets: dict[str, Any],
    scale: float,
    gate: bool = True,
    null_claims: bool = True,
    half_length: float = 1.0,
    moments: Sequence[bool] | None = None,
    kappa: float = 1.0,
    w_noise: float = 0.0,
    k_noise: float = 3.0,
) -> list[Check]:
    """The paper's claims evaluated on one trace (``no_null``: its ``kappa = 0`` twin).
    ``null_claims = False`` (a user's controller) leaves out the claims of the paper's null
    motion (manipulability gain, advantage over ``kappa = 0``, null velocity tracking); arms
    without redundancy (``r = 0``: no null velocity) have no null velocity to track.
    ``half_length`` (m) scales the moments ``moments`` of a rigid grasp (:func:`v_i_error`).
    ``kappa``: the scenario's null-motion gain (0: the null claims do not apply);
    ``w_noise``: the relative step-halving change of ``w_end`` on this plant, ``k_noise`` its
    factor (module doc: the margin of "beats")."""
    b = budgets
    pre = f"L4 {plant}"

    def add(
        label: str, value: float, budget: float, unit: str, detail: str, kind: str = "max"
    ) -> None:
        bud = scaled(budget, scale, kind)
        checks.append(Check(f"{pre} {label}", "L4", value, bud, unit, name, detail, kind, gate))

    def na(label: str, budget: float, unit: str, why: str, kind: str = "max") -> None:
        checks.append(
            Check.not_applicable(f"{pre} {label}", "L4", budget, unit, name, why, kind, gate)
        )

    checks: list[Check] = []
    if tr.get("failure") or len(tr["t"]) == 0:
        add("run completed", 1.0, 0.0, "1", tr.get("failure") or "empty")
        return checks
    e = tr["e"][-1]
    add(
        "final position error",
        float(np.hypot(e[0], e[1])),
        b["final_position"],
        "m",
        "|e_xy| at t_end",
    )
    add("final angle error", float(abs(e[2])), b["final_angle"], "rad", "|e_theta| at t_end")
    rel = v_i_error(tr, half_length, moments)
    mask = tr["t"] >= b["V_I_settle_time"] - 1e-12
    if not mask.any():
        na(
            "V_I within 1%",
            b["V_I_settle"],
            "1",
            f"the run ends before the settle time {b['V_I_settle_time']} s",
        )
    else:
        add(
            "V_I within 1%",
            float(np.max(rel[mask])),
            b["V_I_settle"],
            "1",
            f"max |V_I - V_Id| / V_Id after {b['V_I_settle_time']} s (rigid grasp: every "
            "component, relative to the compression setpoint)",
        )
    add("final V_I", float(rel[-1]), b["final_V_I"], "1", "|V_I - V_Id| / V_Id at t_end")
    add(
        "min penetration",
        float(tr["delta"].min()),
        b["min_delta"],
        "m",
        "contact kept (delta > 0)",
        kind="min",
    )
    w_budget = float(b["w_advantage_min"])
    beats = w_budget >= 0.0
    w_label = "null motion beats kappa = 0" if beats else "null motion keeps w vs kappa = 0"
    null = [
        ("manipulability gain", b.get("w_gain_min"), "min"),
        (w_label, w_budget, "min"),
        ("null velocity tracking", b["null_tracking"], "max"),
    ]
    why = None
    if not null_claims:
        why = "a controller of your own makes no claim of the paper's null motion"
    elif np.asarray(tr["n_dot"]).reshape(len(tr["t"]), -1).shape[1] == 0:
        why = "r = 0: the arms have no null space, so no null motion"
    elif kappa == 0.0:
        why = "kappa = 0: no null motion (the run would be compared with itself)"
    if why is not None:
        for label, budget, kind in null:
            if budget is not None:
                na(label, float(budget), "1", why, kind)
        return checks
    w0, w1 = tr["w"][0], tr["w"][-1]
    if "w_gain_min" in b:
        add(
            "manipulability gain",
            float(np.min(w1 / w0 - 1.0)),
            b["w_gain_min"],
            "1",
            "min over arms of w_end / w_0 - 1 (the paper's scenario: +65%)",
            kind="min",
        )
    margin = k_noise * 2.0 * float(w_noise)
    budget = max(w_budget, margin) if beats else w_budget
    how = (
        f"budget max({w_budget:g}, {k_noise:g} x 2 x step-halving change of w_end "
        f"{float(w_noise):.1e})"
        if beats
        else "does not lower w by more than the budget"
    )
    if no_null is not None:
        if no_null.get("failure") or len(no_null["t"]) == 0:
            add(
                w_label,
                float("nan"),
                budget,
                "1",
                f"kappa = 0 twin did not complete: {no_null.get('failure')}",
                kind="min",
            )
        else:
            adv = float(np.min(w1 / no_null["w"][-1] - 1.0))
            add(
                w_label,
                adv,
                budget,
                "1",
                f"min over arms of w_end / w_end(kappa = 0) - 1; {how}",
                kind="min",
            )
    mask = tr["t"] >= b["null_from"] - 1e-12
    if not mask.any():
        na(
            "null velocity tracking",
            b["null_tracking"],
            "1",
            f"the run ends before null_from = {b['null_from']} s",
        )
        return checks
    scale_nd = float(np.max(np.abs(tr["n_dot_d"]))) or 1.0
    trk = float(np.max(np.abs(tr["n_dot"][mask] - tr["n_dot_d"][mask]))) / scale_nd
    add(
        "null velocity tracking",
        trk,
        b["null_tracking"],
        "1",
        f"max |n_dot - n_dot_d| / max |n_dot_d| after {b['null_from']} s",
    )
    return checks
