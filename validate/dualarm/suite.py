"""Validation suites: which scenarios and levels run, and the CLI glue of ``dualarm validate``."""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

import dualarm
from dualarm.checks import Check, load_tolerances, tol_scale
from dualarm.errors import ValidationError

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "models"
SUITES = {
    "paper": {"model": "paper.json", "scenarios": ["paper_rac.json", "paper_impedance.json"]},
}
SUITES["all"] = SUITES["paper"]


def l1_checks(model, variant: str, budgets: dict, scale: float) -> list[Check]:
    """Level L1 (static Rust vs MuJoCo) checks for one model and variant."""
    from dualarm.static import static_check

    r = static_check(model, variant, int(budgets["n_states"]))
    checks = [
        Check(
            f"L1 {variant} {key}",
            "L1",
            val,
            budgets[key.split(".")[1]] * scale,
            detail=f"max |Rust - MuJoCo| over {r.n_states} random states",
        )
        for key, val in r.max_abs.items()
    ]
    checks.append(
        Check(
            f"L1 {variant} compiled parameters",
            "L1",
            r.parameters_max_abs,
            budgets["parameters"] * scale,
            detail="max |MJCF - JSON|",
        )
    )
    return checks


def print_table(checks: list[Check], out=sys.stdout) -> None:
    """One-screen summary: failures first, then warnings, then passes."""
    order = {"fail": 0, "warn": 1, "pass": 2}
    rows = sorted(checks, key=lambda c: order[c.severity])
    w = max(len(c.name) for c in rows)
    print(f"{'check':<{w}}  {'value':>11}  {'budget':>9}  result", file=out)
    for c in rows:
        print(f"{c.name:<{w}}  {c.value:>11.3e}  {c.budget:>9.2e}  {c.severity.upper()}", file=out)
    n = {s: sum(c.severity == s for c in checks) for s in order}
    print(f"{n['pass']} passed, {n['fail']} failed, {n['warn']} warned", file=out)


def run_cli(args: argparse.Namespace) -> int:
    """``dualarm validate``: run the suite, print the table, write the report; exit code."""
    if args.suite not in SUITES:
        raise ValidationError(f"unknown suite {args.suite!r}; expected one of {sorted(SUITES)}")
    scale = tol_scale(args.tol_scale)
    budgets = load_tolerances()
    variants = args.variant or ["pads", "contact"]
    suite = SUITES[args.suite]
    model = dualarm.load_model(MODELS / suite["model"])
    t0 = time.perf_counter()
    checks: list[Check] = []
    for v in variants:
        if not args.quiet:
            print(f"[L1] {model.name} {v} ...", file=sys.stderr, flush=True)
        checks += l1_checks(model, v, budgets["L1"], scale)
    print_table(checks)
    out = Path(args.out) if args.out else ROOT / "reports" / args.suite
    report = {
        "schema": "dualarm.report/1",
        "suite": args.suite,
        "versions": {
            "dualarm": dualarm.__version__,
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
        "machine": {"platform": platform.platform(), "processor": platform.machine()},
        "wall_s": time.perf_counter() - t0,
        "checks": [c.to_json() for c in checks],
    }
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / ".report.json.tmp"
    tmp.write_text(json.dumps(report, indent=2))
    tmp.replace(out / "report.json")
    return 1 if any(c.severity == "fail" for c in checks) else 0
