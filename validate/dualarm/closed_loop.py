"""Level L3: closed loop, the Rust controller on the Rust plant and on MuJoCo.

Per scenario and MuJoCo variant: the nominal runs, the step-halving reruns of both plants and,
for ``pads``, the stiff-connect rerun of MuJoCo (:mod:`dualarm.floor`). Each compared signal
(object position and angle, ``V_I`` after ``V_I_from``, joints, torques) is a check against a
budget from its floor; ``reference converged`` and ``run completed`` complete the level. The
``contact`` variant (a realism check) keeps fixed budgets: its difference is the physics of
real contact, not a numerical floor.
"""

from __future__ import annotations

import dualarm
from dualarm import localize
from dualarm.checks import Check
from dualarm.floor import Signal, floor_checks, max_diff
from dualarm.mujoco_plant import READERS, run_mujoco


def signals(v_i_from: float) -> list[Signal]:
    """The L3 signals (labels are the check names and the ``tolerances.json`` keys)."""
    return [
        Signal("object position", "phi", slice(0, 2), "m"),
        Signal("object angle", "phi", slice(2, 3), "rad"),
        Signal("V_I", "V_I", None, "N", v_i_from),
        Signal("joints", "q", None, "rad"),
        Signal("torques", "tau", None, "N m"),
    ]


def runs(
    scenario,
    variant: str,
    reference: dict,
    rust: dict | None = None,
    model=None,
    mjcf_file=None,
) -> dict:
    """The traces L3 compares: ``rust, rust_half, mujoco, mujoco_half`` and (pads)
    ``mujoco_stiff``. ``reference`` holds ``substeps`` and ``connect_factor``."""
    s = dualarm.as_scenario(scenario)
    sub = int(reference["substeps"])
    kw = {"model": model, "mjcf_file": mjcf_file}
    out = {
        "rust": rust if rust is not None else dualarm.simulate(s),
        "rust_half": dualarm.simulate(s.with_substeps(2 * s.substeps)),
        "mujoco": run_mujoco(s, variant, substeps=sub, **kw),
        "mujoco_half": run_mujoco(s, variant, substeps=2 * sub, **kw),
        "mujoco_stiff": None,
    }
    if READERS[variant].connect:
        out["mujoco_stiff"] = run_mujoco(
            s,
            variant,
            substeps=2 * sub,
            connect_scale=float(reference["connect_factor"]),
            **kw,
        )
    return out


def l3_checks(
    name: str,
    variant: str,
    r: dict,
    budgets: dict,
    scale: float,
    scenario=None,
    localize_failures: bool = True,
) -> list[Check]:
    """Level L3 checks of one scenario and variant from its :func:`runs`; a failing signal
    check of ``pads`` gets the parameters that explain the difference (``suspects``,
    :mod:`dualarm.localize`) when ``scenario`` is given."""
    localize_failures = localize_failures and scenario is not None
    b = budgets[variant]
    gate = bool(b.get("gate", True))
    sigs = signals(float(b["V_I_from"]))
    prefix = f"L3 {variant}"
    if READERS[variant].connect:
        checks = floor_checks(prefix, "L3", name, sigs, r, b, scale, gate)
        failing = [c for c in checks if c.severity == "fail" and c.floor is not None]
        if failing and localize_failures and not r["rust"].get("failure"):
            budgets = {sig.label: c.budget for sig, c in zip(sigs, checks, strict=False)}
            sus = localize.closed_loop_suspects(scenario, r["rust"], r["mujoco"], sigs, budgets)
            for c in failing:
                c.suspects = sus
    else:
        checks = []
        for sig in sigs:
            key = sig.label.replace(" ", "_")
            after = f" after {sig.t_from} s" if sig.t_from > 0 else ""
            checks.append(
                Check(
                    f"{prefix} {sig.label}",
                    "L3",
                    max_diff(r["rust"], r["mujoco"], sig),
                    b[key] * scale,
                    sig.unit,
                    name,
                    f"max |Rust - MuJoCo|{after}; MuJoCo step-halving "
                    f"{max_diff(r['mujoco'], r['mujoco_half'], sig):.1e} (realism budget)",
                    gate=gate,
                )
            )
    rust, mj = r["rust"], r["mujoco"]
    complete = min(len(rust["t"]), len(mj["t"])) / max(len(rust["t"]), 1)
    why = mj.get("failure") or rust.get("failure") or ""
    for key in ("mujoco_half", "mujoco_stiff", "rust_half"):
        tr = r.get(key)
        if tr is not None and tr.get("failure") and not why:
            why = f"{key} rerun: {tr['failure']}"
            complete = min(complete, len(tr["t"]) / max(len(rust["t"]), 1))
    checks.append(
        Check(
            f"{prefix} run completed",
            "L3",
            1.0 - complete,
            0.0,
            "",
            name,
            why or "every run reached t_end",
            gate=gate,
        )
    )
    return checks
