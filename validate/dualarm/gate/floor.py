"""The numerical floor of a Rust-vs-MuJoCo comparison, and budgets derived from it.

Two plants of the same mechanics never agree exactly: each integrates with a finite step, and
MuJoCo's ``connect`` that pins a tip to its pad is a soft constraint: ``(A + R) f = a_ref - a_0``
with a reference spring (``solref``, stiffness ``~ 1/tau^2``) and a regularisation ``R = (1 -
d)/d diagApprox`` (``d`` at most 0.9999). Each comparison measures its own floor by reruns,
per signal (max over time of the absolute difference):

- ``step_rust``: Rust plant with twice the RK4 substeps against the nominal run;
- ``step_mujoco``: MuJoCo with twice the physics substeps against the nominal run;
- ``connect`` (pads only): MuJoCo at twice the substeps with the connects 4x stiffer (time
  constant halved, ``R`` quartered: :meth:`dualarm.reference.mujoco_plant.PadsReader.scale_connect`)
  against MuJoCo at twice the substeps; the soft-connect error of the nominal run is ``4/3`` of
  that difference (Richardson: each part's error scales with its compliance).

``floor = step_rust + step_mujoco + 4/3 connect`` and the budget of the check is
``min(ceiling, max(abs_min, k * floor))`` with ``k``, ``abs_min`` and ``ceiling`` per signal in
``tolerances.json``. A budget that hits its ceiling says so: the reference cannot then resolve
errors below it. A second check per comparison asserts that the reference is converged: its
own step-halving change is below ``converged`` (1/10) of every budget.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dualarm.gate.checks import Check, scaled

#: Richardson factor of the soft-connect error from the 4x-stiffer rerun's difference.
RICHARDSON = 4.0 / 3.0


@dataclass(frozen=True)
class Signal:
    """A compared signal: report label, trace key, columns, unit, ``t_from`` (s)."""

    label: str
    key: str
    cols: slice | None
    unit: str
    t_from: float = 0.0

    @property
    def budget_key(self) -> str:
        """The signal's key in ``tolerances.json`` (``object position`` -> ``object_position``)."""
        return self.label.replace(" ", "_")

    @property
    def after(self) -> str:
        """`` after <t_from> s`` for a check's detail, or nothing."""
        return f" after {self.t_from} s" if self.t_from > 0 else ""


def weld_floor(step_rust: float, step_mujoco: float, weld: float) -> float:
    """The floor of a 3-D comparison (its welds in place of the planar connects):
    ``step_rust + step_mujoco + 4/3 weld``, ``weld`` the welds' time-constant-halving
    difference (Richardson, as the planar ``connect`` term of :func:`floor_of`)."""
    return step_rust + step_mujoco + RICHARDSON * weld


#: A 3-D comparison's budget over its floor (L2 and L3): measured over 200 random correct
#: variants (``dualarm sweep --levels``), the largest ratio was 1.55 at L2, 1.05 at L3.
WELD_K = 4.0


def weld_checks(
    level: str,
    label: str,
    over: str,
    runs: dict[str, dict[str, float]],
    units: dict[str, str],
    scenario: str = "",
) -> list[Check]:
    """One check per signal of a 3-D comparison (L2's free chain, L3's closed loop): the
    difference ``runs["diff"][key]`` (max over the run of ``|Rust - MuJoCo|``) against
    :data:`WELD_K` x its floor (:func:`weld_floor` of ``runs["step_rust"]``,
    ``runs["step_mujoco"]`` and ``runs["weld"]``, the reruns' differences). The check is named
    ``"<label> <key>"``; its detail says what it compared ``over``. Not applicable only where the
    signal is identically the same on both plants and every rerun (floor and difference 0:
    nothing to compare); a difference over a zero floor fails (budget 0)."""
    out = []
    for key, v in runs["diff"].items():
        st_r, st_m, weld = runs["step_rust"][key], runs["step_mujoco"][key], runs["weld"][key]
        floor = weld_floor(st_r, st_m, weld)
        name = f"{label} {key}"
        if floor == 0.0 and v == 0.0:
            out.append(
                Check.not_applicable(
                    name,
                    level,
                    0.0,
                    units[key],
                    scenario,
                    "identically the same on both plants and every rerun "
                    "(the run does not move it): nothing to compare",
                )  # fmt: skip
            )
            continue
        out.append(
            Check(
                name,
                level,
                v,
                WELD_K * floor,
                units[key],
                scenario,
                f"max |Rust - MuJoCo| over {over}; budget {WELD_K:g} x floor {floor:.3e} (step "
                f"Rust {st_r:.2e}, step MuJoCo {st_m:.2e}, weld 4/3 x {weld:.2e}); ratio to "
                f"the floor {v / floor if floor else 0:.2f}",
                floor={"step_rust": st_r, "step_mujoco": st_m, "weld": weld},
            )
        )
    return out


def max_diff(a: dict[str, Any], b: dict[str, Any], sig: Signal) -> float:
    """Max over rows (``t >= sig.t_from``) and columns of ``|a - b|`` for ``sig``; rows both
    traces have (a failed run is shorter); NaN when none."""
    n = min(len(a["t"]), len(b["t"]))
    mask = a["t"][:n] >= sig.t_from - 1e-12
    da, db = a[sig.key][:n][mask], b[sig.key][:n][mask]
    if sig.cols is not None:
        da, db = da[:, sig.cols], db[:, sig.cols]
    d = np.abs(da - db)
    return float(d.max()) if d.size else float("nan")


def floor_of(runs: dict[str, Any], sig: Signal) -> dict[str, float]:
    """Per-signal difference and floor terms of ``runs`` (keys ``rust, rust_half, mujoco,
    mujoco_half`` and optionally ``mujoco_stiff``)."""
    out = {
        "diff": max_diff(runs["rust"], runs["mujoco"], sig),
        "step_rust": max_diff(runs["rust"], runs["rust_half"], sig),
        "step_mujoco": max_diff(runs["mujoco"], runs["mujoco_half"], sig),
        "connect": 0.0,
    }
    if runs.get("mujoco_stiff") is not None:
        out["connect"] = RICHARDSON * max_diff(runs["mujoco_half"], runs["mujoco_stiff"], sig)
    out["floor"] = out["step_rust"] + out["step_mujoco"] + out["connect"]
    return out


def budget_of(fl: dict[str, float], b: dict[str, Any], key: str) -> tuple[float, str]:
    """The budget of signal ``key`` from its floor and the settings ``b`` (``k``, ``abs_min``,
    ``ceiling``), and how it was set."""
    k = float(b["k"])
    lo = float(b["abs_min"][key])
    hi = float(b["ceiling"][key])
    raw = k * fl["floor"]
    if not np.isfinite(raw):
        return hi, "ceiling (floor not measurable)"
    if raw > hi:
        return hi, f"ceiling: the reference cannot resolve below {hi:.1e}"
    if raw < lo:
        return lo, "abs_min"
    return raw, f"{k:g} x floor"


def window_not_applicable(
    prefix: str, level: str, scenario: str, sig: Signal, budget: float, t_end: float, gate: bool
) -> Check:
    """The check of ``sig`` when the run ends (``t_end``, s) before its window starts."""
    return Check.not_applicable(
        f"{prefix} {sig.label}",
        level,
        budget,
        sig.unit,
        scenario,
        f"the run ends ({t_end:g} s) before the window{sig.after}",
        gate=gate,
    )


def floor_checks(
    prefix: str,
    level: str,
    scenario: str,
    signals: list[Signal],
    runs: dict[str, Any],
    b: dict[str, Any],
    scale: float,
    gate: bool = True,
    t_end: float = float("inf"),
    converged_note: str = "",
) -> list[Check]:
    """One check per signal (``|Rust - MuJoCo|`` against the budget from its floor) and one
    that the MuJoCo reference is converged (its detail ends with ``converged_note``). A signal
    whose window starts after the scenario's ``t_end`` (s) is not applicable (nothing to
    compare), and so is the convergence check when no signal applies."""
    checks = []
    worst_conv = 0.0
    worst_name = ""
    applicable = [sig for sig in signals if sig.t_from <= t_end + 1e-12]
    for sig in signals:
        if sig not in applicable:
            budget = scaled(float(b["abs_min"][sig.budget_key]), scale)
            checks.append(window_not_applicable(prefix, level, scenario, sig, budget, t_end, gate))
            continue
        fl = floor_of(runs, sig)
        budget, how = budget_of(fl, b, sig.budget_key)
        budget = scaled(budget, scale)
        checks.append(
            Check(
                f"{prefix} {sig.label}",
                level,
                fl["diff"],
                budget,
                sig.unit,
                scenario,
                f"max |Rust - MuJoCo|{sig.after}; floor {fl['floor']:.2e} (Rust step-halving "
                f"{fl['step_rust']:.1e}, MuJoCo step-halving {fl['step_mujoco']:.1e}, soft "
                f"connect {fl['connect']:.1e}); budget {how}",
                gate=gate,
                floor={k: float(v) for k, v in fl.items()},
            )
        )
        conv = fl["step_mujoco"] / budget if budget > 0 else float("inf")
        if not np.isfinite(conv) or conv > worst_conv:
            worst_conv, worst_name = conv, sig.label
    if not applicable:
        checks.append(
            Check.not_applicable(
                f"{prefix} reference converged",
                level,
                float(b["converged"]),
                "1",
                scenario,
                "no signal to compare",
                gate=gate,
            )
        )
        return checks
    checks.append(
        Check(
            f"{prefix} reference converged",
            level,
            worst_conv,
            float(b["converged"]),
            "1",
            scenario,
            f"max over signals of MuJoCo step-halving change / budget (worst: {worst_name})"
            + converged_note,
            gate=gate,
        )
    )
    return checks


def completed_check(
    prefix: str, level: str, scenario: str, runs: dict[str, Any], steps: int, gate: bool = True
) -> Check:
    """``<prefix> run completed``: the shortest of the comparison's traces against the
    ``steps`` periods asked for (0 when every run reached the end), naming every run that
    stopped and why."""
    traces = {k: tr for k, tr in runs.items() if isinstance(tr, dict)}
    why = "; ".join(f"{k}: {tr['failure']}" for k, tr in traces.items() if tr.get("failure"))
    done = min(len(tr["t"]) for tr in traces.values()) / max(steps, 1)
    return Check(
        f"{prefix} run completed",
        level,
        1.0 - done,
        0.0,
        "1",
        scenario,
        why or "every run completed",
        gate=gate,
    )
