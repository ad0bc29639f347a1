"""Level L3: closed loop, the Rust controller on the Rust plant and on MuJoCo.

Per scenario and MuJoCo variant: the nominal runs, the step-halving reruns of both plants and,
for ``pads``, the stiff-connect rerun of MuJoCo (:mod:`dualarm.gate.floor`). Each compared signal
(object position and angle, ``V_I`` after ``V_I_from``, joints, torques) is a check against a
budget from its floor; ``reference converged`` and ``run completed`` complete the level. The
``contact`` variant (a realism check) keeps fixed budgets: its difference is the physics of
real contact, not a numerical floor.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any

import dualarm
from dualarm import parallel
from dualarm.gate import localize
from dualarm.gate.checks import Check, scaled
from dualarm.gate.floor import (
    Signal,
    completed_check,
    floor_checks,
    max_diff,
    window_not_applicable,
)
from dualarm.reference.mujoco_plant import READERS, run_mujoco
from dualarm.reference.settings import RunSettings

if TYPE_CHECKING:
    from dualarm._core import Model, Scenario


def signals(v_i_from: float) -> list[Signal]:
    """The L3 signals (labels are the check names and the ``tolerances.json`` keys)."""
    return [
        Signal("object position", "phi", slice(0, 2), "m"),
        Signal("object angle", "phi", slice(2, 3), "rad"),
        Signal("V_I", "V_I", None, "N", v_i_from),
        Signal("joints", "q", None, "rad"),
        Signal("torques", "tau", None, "N m"),
    ]


def mujoco_jobs(
    scenario: Scenario | str | Path,
    variant: str,
    reference: RunSettings,
    model: Model | None = None,
    mjcf_file: str | PathLike[str] | None = None,
    controller: Any = None,
    substeps: int | None = None,
) -> dict[str, Any]:
    """The MuJoCo runs L3 compares, not yet run: ``mujoco``, ``mujoco_half`` and (pads)
    ``mujoco_stiff``, each a call without arguments (for :func:`dualarm.parallel.run_all`);
    at ``substeps`` (default the reference's)."""
    s = dualarm.as_scenario(scenario)
    sub = int(substeps or reference.substeps)
    kw = {"model": model, "mjcf_file": mjcf_file, "controller": controller}
    jobs = {
        "mujoco": lambda: run_mujoco(s, variant, substeps=sub, **kw),
        "mujoco_half": lambda: run_mujoco(s, variant, substeps=2 * sub, **kw),
    }
    if READERS[variant].connect:
        factor = reference.connect_factor
        jobs["mujoco_stiff"] = lambda: run_mujoco(
            s, variant, substeps=2 * sub, connect_scale=factor, **kw
        )
    return jobs


def runs(
    scenario: Scenario | str | Path,
    variant: str,
    reference: RunSettings,
    rust: dict[str, Any] | None = None,
    rust_half: dict[str, Any] | None = None,
    model: Model | None = None,
    mjcf_file: str | PathLike[str] | None = None,
    controller: Any = None,
) -> dict[str, Any]:
    """The traces L3 compares: ``rust, rust_half, mujoco, mujoco_half`` and (pads)
    ``mujoco_stiff``. ``reference``: the MuJoCo run settings; ``rust`` and
    ``rust_half`` may be given (the Rust runs do not depend on the variant). ``controller``:
    a user's controller class (:mod:`dualarm.controllers`) instead of the scenario's. The MuJoCo
    runs go on in parallel threads (:mod:`dualarm.parallel`)."""
    s = dualarm.as_scenario(scenario)
    jobs = mujoco_jobs(s, variant, reference, model, mjcf_file, controller)
    done = dict(zip(jobs, parallel.run_all(list(jobs.values())), strict=True))
    return assemble(s, done, rust, rust_half, controller)


def assemble(
    s: Scenario,
    done: dict[str, Any],
    rust: dict[str, Any] | None = None,
    rust_half: dict[str, Any] | None = None,
    controller: Any = None,
) -> dict[str, Any]:
    """The :func:`runs` dict from finished MuJoCo runs ``done`` (names of
    :func:`mujoco_jobs`) and the Rust runs (run here when not given)."""
    return {
        "rust": rust if rust is not None else dualarm.simulate(s, controller=controller),
        "rust_half": rust_half if rust_half is not None else rust_half_run(s, controller),
        "mujoco": done["mujoco"],
        "mujoco_half": done["mujoco_half"],
        "mujoco_stiff": done.get("mujoco_stiff"),
    }


def refine(
    s: Scenario,
    variant: str,
    reference: RunSettings,
    budgets: dict[str, Any],
    scale: float,
    done: dict[str, Any],
    rust: dict[str, Any] | None,
    rust_half: dict[str, Any] | None,
    twin: Scenario | None = None,
    **kw: Any,
) -> tuple[dict[str, Any], int | None]:
    """The MuJoCo runs ``done`` of ``variant`` (:func:`mujoco_jobs`' names, and ``twin`` the
    ``kappa = 0`` scenario's run at the same substeps, if any) with a converged reference:
    while the ``reference converged`` check is not a pass (the reference's own step-halving
    change above ``converged`` x a budget), the substeps double (the half-step run becomes the
    reference; new half-step, stiff-connect and twin runs), up to ``reference.max_substeps``.
    A correct model then shows no warning for want of resolution; a wrong one still fails,
    since the budgets come from the floor, not from the difference. Returns the runs and the
    substeps they are at (``None``: the reference's own). ``kw``: ``model``, ``mjcf_file``,
    ``controller``, ``say`` (progress)."""
    say = kw.pop("say", None) or (lambda msg: None)
    sub, top = reference.substeps, reference.max_substeps
    b = budgets[variant]
    # the twin runs the scenario's own controller
    mkw: dict[str, Any] = {k: kw.get(k) for k in ("model", "mjcf_file")}
    refined = None
    while READERS[variant].connect and 2 * sub <= top:
        runs = assemble(s, done, rust, rust_half, kw.get("controller"))
        sigs = signals(float(b["V_I_from"]))
        conv = floor_checks("", "L3", s.name, sigs, runs, b, scale, True, s.t_end)[-1]
        if conv.severity in ("pass", "na"):
            break
        sub *= 2
        refined = sub
        say(
            f"[run] {s.name}: MuJoCo {variant} reference not converged ({conv.value:.3g}): "
            f"{sub} substeps"
        )
        jobs = mujoco_jobs(s, variant, reference, substeps=sub, **kw)
        jobs.pop("mujoco")  # the previous half-step run is this reference
        if twin is not None and "twin" in done:
            jobs["twin"] = lambda n=sub: run_mujoco(twin, variant, substeps=n, **mkw)
        new = dict(zip(jobs, parallel.run_all(list(jobs.values())), strict=True))
        done = {**done, "mujoco": done["mujoco_half"], **new}
    return done, refined


def rust_half_run(s: Scenario, controller: Any = None) -> dict[str, Any]:
    """The Rust plant's step-halving rerun (twice its RK4 substeps)."""
    return dualarm.simulate(s.with_substeps(2 * s.substeps), controller=controller)


def l3_checks(
    scenario: Scenario,
    variant: str,
    r: dict[str, Any],
    budgets: dict[str, Any],
    scale: float,
    localize_failures: bool = True,
    controller: Any = None,
    substeps: int | None = None,
) -> list[Check]:
    """Level L3 checks of one scenario and variant from its :func:`runs`; a failing signal
    check of ``pads`` gets the parameters that explain the difference (``suspects``,
    :mod:`dualarm.gate.localize`) unless ``localize_failures`` is off. ``substeps``: those of a
    reference :func:`refine` took above the default, said in ``reference converged``."""
    name = scenario.name
    b = budgets[variant]
    gate = bool(b.get("gate", True))
    sigs = signals(float(b["V_I_from"]))
    prefix = f"L3 {variant}"
    if READERS[variant].connect:
        note = f"; reference refined to {substeps} substeps" if substeps else ""
        checks = floor_checks(prefix, "L3", name, sigs, r, b, scale, gate, scenario.t_end, note)
        if localize_failures:
            localize.attach_suspects(
                checks,
                sigs,
                scenario,
                r,
                lambda pm: dualarm.simulate(scenario, pm, controller=controller),
            )
    else:
        checks = [
            Check(
                f"{prefix} {sig.label}",
                "L3",
                max_diff(r["rust"], r["mujoco"], sig),
                scaled(b[sig.budget_key], scale),
                sig.unit,
                name,
                f"max |Rust - MuJoCo|{sig.after}; MuJoCo step-halving "
                f"{max_diff(r['mujoco'], r['mujoco_half'], sig):.1e} (realism budget)",
                gate=gate,
            )
            if sig.t_from <= scenario.t_end + 1e-12
            else window_not_applicable(
                prefix, "L3", name, sig, scaled(b[sig.budget_key], scale), scenario.t_end, gate
            )
            for sig in sigs
        ]
    checks.append(completed_check(prefix, "L3", name, r, scenario.steps, gate))
    return checks
