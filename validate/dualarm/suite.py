"""Validation suites and the CLI glue of ``dualarm validate``.

Suite ``paper`` (also ``all``, the same today): on the reference model, L1 for both MJCF
variants and L2; for ``paper_rac`` and ``paper_impedance`` the Rust plant and MuJoCo (pads,
and contact as a non-gating realism check), L3 for each variant and L4 on every trace (with the
``*_no_null`` twins for the manipulability comparison). ``--scenario FILE`` runs given files
instead (L1/L2 on their model, L3/L4 with the budgets of their name or the defaults).
"""

from __future__ import annotations

from collections.abc import Callable
from os import PathLike
from typing import TYPE_CHECKING, Any, TextIO

if TYPE_CHECKING:
    from dualarm._core import Model, Scenario

import argparse
import datetime
import hashlib
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

import dualarm
from dualarm import parallel
from dualarm.errors import ValidationError
from dualarm.gate.checks import (
    Check,
    load_tolerances,
    ratio,
    scaled,
    summary,
    summary_line,
    suspect_estimate,
    tol_scale,
    unit_text,
)
from dualarm.levels import claims, closed_loop, open_loop
from dualarm.outputs.output_schemas import REPORT_ID as SCHEMA
from dualarm.outputs.report import ReportWriter
from dualarm.outputs.staging import check_replaceable
from dualarm.paths import MODELS, default_out, display_path
from dualarm.reference import mjcf
from dualarm.reference.mujoco_plant import READERS, contact_realism, run_mujoco
from dualarm.reference.settings import RunSettings

SUITES = {
    "paper": ["paper_rac.json", "paper_impedance.json"],
    # the rigid grasp (section 2.2): compression only, then with shear and bending, and the
    # paper's 3-link arms (r = 0)
    "rigid": [
        "paper_rigid_rac.json",
        "paper_rigid_impedance.json",
        "paper_rigid_shear_rac.json",
        "paper_rigid_shear_impedance.json",
        "paper_rigid3_rac.json",
        "paper_rigid3_impedance.json",
    ],
}
# three arms in the plane (object.contacts: the pair at the end faces, a third from below),
# point and rigid grasps; a suite of its own (~30 s), not in "all"
SUITES["three"] = [
    "paper_three_rac.json",
    "paper_three_impedance.json",
    "paper_rigid_three_rac.json",
    "paper_rigid_three_impedance.json",
]
SUITES["all"] = SUITES["paper"] + SUITES["rigid"]
#: The suites whose report also holds the 3-D suite (``--suite spatial``'s scenes and
#: scenarios, :mod:`dualarm.spatial.spatial_suite`), in the same report.
WITH_SPATIAL = ("all",)


@dataclass
class SuiteResult:
    """Checks, traces and timing of one suite run."""

    checks: list[Check] = field(default_factory=list)
    traces: dict[str, dict[str, Any]] = field(default_factory=dict)
    wall_s: float = 0.0


#: Units of the L1 differences, by the key's last part (``arm1.J`` -> ``J``) or whole key.
L1_UNITS = {
    "tip": "m",
    "tip_angle": "rad",
    "J": "m/rad",
    "Jdot_qdot": "m/s^2",
    "M": "kg m^2",
    "h": "N m",
    "object.M": "kg, kg m^2",
    "object.W": "N, N m",
    "object.WB": "N, N m",
    "object.size": "m",
    "pads.points": "m",
    "pads.spring": "N",
    "pads.rigid_springs": "N, N m",
    "pads.mass": "kg",
    "box.size": "m",
}


def l1_unit(key: str) -> str:
    """The unit of an L1 difference ``key`` (``arm1.J``, ``object.W`` ...)."""
    return L1_UNITS.get(key) or L1_UNITS.get(key.split(".", 1)[-1], "")


def l1_checks(
    model: Model,
    variant: str,
    budgets: dict[str, Any],
    scale: float,
    mjcf_file: str | PathLike[str] | None = None,
    mujoco_model: Model | None = None,
) -> list[Check]:
    """Level L1 (static Rust vs MuJoCo) checks for one model and variant."""
    from dualarm.levels.static import static_check

    r = static_check(
        model,
        variant,
        int(budgets["n_states"]),
        mjcf_file=mjcf_file,
        mujoco_model=mujoco_model,
    )
    checks = [
        Check(
            f"L1 {variant} {key}",
            "L1",
            val,
            scaled(budgets[key.split(".")[1]], scale),
            l1_unit(key),
            scenario=model.name,
            detail=f"max |Rust - MuJoCo| over {r.n_states} random states",
        )
        for key, val in r.max_abs.items()
    ]
    top = r.suspects[0] if r.suspects else None
    named = f"; worst: {top['parameter']}: {suspect_estimate(top)}" if top else ""
    checks.append(
        Check(
            f"L1 {variant} compiled parameters",
            "L1",
            r.parameters_max_abs,
            scaled(budgets["parameters"], scale),
            "kg, kg m^2, m, rad",
            scenario=model.name,
            detail="max |MJCF - JSON| of masses, inertias, COM offsets, lengths, base" + named,
            suspects=r.suspects[:5] or None,
        )
    )
    return checks


def _sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=MODELS,
            capture_output=True,
            text=True,
            timeout=5,
        )
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=MODELS,
            capture_output=True,
            text=True,
            timeout=5,
        )
        if out.returncode == 0:
            return out.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return "unknown"


def scenario_checks(
    s: Scenario,
    variants: list[str],
    tol: dict[str, Any],
    scale: float,
    model_levels: bool = True,
    mujoco_model: Model | None = None,
    mjcf_file: str | PathLike[str] | None = None,
    say: Callable[[str], object] | None = None,
    controller: Any = None,
) -> tuple[list[Check], dict[str, dict[str, Any]]]:
    """Every level on one scenario: L1 (per variant) and L2 on its model when ``model_levels``,
    then the Rust run, per variant the L3 runs, and L4 on every trace against its ``kappa = 0``
    twin. Returns the checks and the traces (``<name>_rust``, ``<name>_mujoco-<variant>``).
    ``controller``: a user's controller class run instead of the scenario's (L4 then with
    ``L4.default``, or ``L4.default_rigid``, and without the null-motion claims)."""
    say = say or (lambda msg: None)
    ref = RunSettings.from_budgets(tol)
    if not mjcf.contact_variant_applies(s.model):  # two arms' point contacts only
        variants = [v for v in variants if v == "pads"]
    kw: dict[str, Any] = {"model": mujoco_model, "mjcf_file": mjcf_file}
    ckw: dict[str, Any] = {"controller": controller}
    user = controller is not None
    checks: list[Check] = []
    traces: dict[str, dict[str, Any]] = {}
    if model_levels:
        for v in variants:
            say(f"[L1] {s.model.name} {v}")
            checks += l1_checks(s.model, v, tol["L1"], scale, mjcf_file, mujoco_model)
        say(f"[L2] {s.model.name} open loop")
        checks += open_loop.l2_checks(s, tol["L2"], ref, scale, **kw)
    say(f"[run] {s.name}: Rust plant")
    rust = dualarm.simulate(s, **ckw)
    if any(not READERS[v].connect for v in variants):  # realism fields to compare with
        rust.update(contact_realism(rust, s.model))
    traces[f"{s.name}_rust"] = rust
    l4 = claims.budgets(tol["L4"], s.name, s.model.object.rigid, user)
    # the kappa = 0 twin only where the null-motion claims apply (kappa = 0: it is the run;
    # r = 0: no null space, the twin would be the run again)
    m = s.model.object.task_dim
    no_null = user or s.kappa == 0.0 or all(arm.n <= m for arm in s.model.arms)
    twin = None if no_null else s.with_kappa(0.0)
    twin_rust = None if twin is None else dualarm.simulate(twin)
    a = s.model.object.half_length
    rust_half = closed_loop.rust_half_run(s, controller) if variants or twin else None
    lkw: dict[str, Any] = {
        "half_length": a,
        "moments": [n.startswith(("bending", "torsion")) for n in s.model.object.internal_names],
        "kappa": s.kappa,
        "k_noise": float(tol["L3"]["pads"]["k"]),
    }
    checks += claims.l4_checks(
        s.name,
        "rust",
        rust,
        twin_rust,
        l4,
        scale,
        null_claims=not user,
        w_noise=claims.w_noise(rust, rust_half),
        **lkw,
    )
    # every MuJoCo run of the scenario at once, in parallel threads (dualarm.parallel)
    jobs: dict[tuple[str, str], object] = {}
    for v in variants:
        for key, fn in closed_loop.mujoco_jobs(s, v, ref, **kw, **ckw).items():
            jobs[(v, key)] = fn
        if bool(tol["L3"][v].get("gate", True)) and twin is not None:
            jobs[(v, "twin")] = lambda v=v: run_mujoco(twin, v, substeps=ref.substeps, **kw)
    if variants:
        say(f"[run] {s.name}: MuJoCo {', '.join(variants)} ({len(jobs)} runs)")
    done = dict(zip(jobs, parallel.run_all(list(jobs.values())), strict=True))
    for v in variants:
        mine = {key: tr for (vv, key), tr in done.items() if vv == v}
        mine, sub = closed_loop.refine(
            s, v, ref, tol["L3"], scale, mine, rust, rust_half, twin, **kw, **ckw, say=say
        )
        runs = closed_loop.assemble(s, mine, rust, rust_half, controller)
        mj = runs["mujoco"]
        traces[f"{s.name}_mujoco-{v}"] = mj
        checks += closed_loop.l3_checks(s, v, runs, tol["L3"], scale, **ckw, substeps=sub)
        gate = bool(tol["L3"][v].get("gate", True))
        checks += claims.l4_checks(
            s.name,
            f"mujoco-{v}",
            mj,
            mine.get("twin"),
            l4,
            scale,
            gate=gate,
            null_claims=not user,
            w_noise=claims.w_noise(mj, runs.get("mujoco_half")),
            **lkw,
        )
    return checks, traces


def run_suite(
    scenarios: list[Any],
    variants: list[str],
    scale: float,
    progress: Callable[[str], object] | None = None,
    mujoco_model: Model | None = None,
    mjcf_file: str | PathLike[str] | None = None,
    controller: Any = None,
) -> SuiteResult:
    """Run every level on ``scenarios`` (Scenario objects). ``mujoco_model`` (tests) builds
    the MuJoCo side from another model than the scenario's, so that a deliberately wrong Rust
    model can be put against the true plant; ``mjcf_file`` runs the user's own MJCF instead
    of the generated one."""
    tol = load_tolerances()
    res = SuiteResult()
    t0 = time.perf_counter()
    models_done = set()
    for s in scenarios:
        first = s.model.file not in models_done
        models_done.add(s.model.file)
        checks, traces = scenario_checks(
            s, variants, tol, scale, first, mujoco_model, mjcf_file, progress, controller
        )
        res.checks += checks
        res.traces.update(traces)
    res.wall_s = time.perf_counter() - t0
    return res


def suspect_groups(checks: list[Check]) -> list[dict[str, Any]]:
    """The suspects of the gating failures, one group per scenario and level (the checks of
    a level share one ranking): ``{scenario, level, checks, ranked}``."""
    groups: dict[tuple[str, str], dict[str, Any]] = {}
    for c in checks:
        if c.gating_failure and c.suspects:
            g = groups.setdefault(
                (c.scenario, c.level),
                {"scenario": c.scenario, "level": c.level, "checks": [], "ranked": c.suspects},
            )
            g["checks"].append(c.name)
    return list(groups.values())


def print_table(checks: list[Check], out: TextIO | None = None) -> None:
    """One-screen summary: every check that is not a pass on its own line (gating first),
    and the passes grouped by scenario and level with the worst value/budget ratio."""
    out = out or sys.stdout
    order = {"fail": 0, "warn": 1, "pass": 2}
    bad = sorted(
        (c for c in checks if c.severity in order and c.severity != "pass"),
        key=lambda c: (not c.gate, order[c.severity]),
    )
    not_applicable = [c for c in checks if c.severity == "na"]
    groups: dict[tuple[str, str], list[Check]] = {}
    for c in checks:
        if c.severity == "pass":
            groups.setdefault(
                (
                    c.scenario,
                    " ".join(c.name.split(" ")[:2]) + ("" if c.gate else " (realism)"),
                ),
                [],
            ).append(c)
    ws = max([16, *(len(s) for s, _ in groups)])  # aligned for any scenario name
    wl = max([28, *(len(label) for _, label in groups)])
    print(f"{'scenario':<{ws}} {'checks':<{wl}} {'result':>8}  worst value / budget", file=out)
    for (scen, label), cs in groups.items():
        worst = max(cs, key=ratio)
        print(
            f"{scen:<{ws}} {label:<{wl}} {len(cs):>3} pass  {ratio(worst):6.2f}  ({worst.name})",
            file=out,
        )
    for c in not_applicable:
        print(f"N/A   {c.scenario} {c.name}: {c.na}", file=out)
    for c in bad:
        cmp_ = ">=" if c.kind == "min" else "<="
        note = "" if c.gate else " (realism, not gating)"
        print(
            f"{c.severity.upper():<5} {c.scenario} {c.name}: {c.value:.3e} {cmp_} "
            f"{c.budget:.2e}{unit_text(c.unit)}{note}",
            file=out,
        )
    for g in suspect_groups(checks):
        top = g["ranked"][0]
        print(
            f"SUSPECT {g['scenario']} {g['level']}: {top['parameter']}: {suspect_estimate(top)}"
            + (f", explains {top['explained'] * 100:.1f} %" if "explained" in top else ""),
            file=out,
        )
    print(summary_line(summary(checks)), file=out)


def _document(path: str | PathLike[str]) -> dict[str, Any] | None:
    from dualarm.inputs import read_json

    try:
        result: dict[str, Any] | None = read_json(Path(path), "JSON file")
        return result
    except ValueError:
        return None


def scenario_content(s: Scenario) -> dict[str, Any] | None:
    """The scenario file's document with its model inlined: enough to rebuild the scenario
    anywhere (``dualarm.scenario_from_json(json.dumps(doc))``)."""
    doc = _document(s.file)
    if doc is None:
        return None
    if isinstance(doc.get("model"), str):
        model = _document(Path(s.file).parent / doc["model"])
        if model is None:
            return None
        doc["model"] = model
    return doc


def build_report(
    name: str,
    scenarios: list[Any],
    res: SuiteResult,
    scale: float,
    out_dir: Path,
    variants: list[str],
    t0: float | None = None,
    controller: str | None = None,
    spatial: tuple[list[dict[str, Any]], dict[str, Any]] | None = None,
) -> Path:
    """Write the report directory (JSON, HTML, PNG, GIF, traces) atomically. ``wall_s`` is
    the time from ``t0`` (the run's start) to the report written, plots included.
    ``spatial``: the 3-D scenarios run beside (:func:`dualarm.spatial.spatial_suite.run`'s
    entries and drawings; their checks are in ``res``), written into the same folder.
    ``report.json`` is self-contained: artifact paths relative to the report folder, the model
    and every scenario embedded (``content``), so ``dualarm report`` re-renders it anywhere."""
    t0 = time.perf_counter() - res.wall_s if t0 is None else t0
    writer = ReportWriter(out_dir)
    try:
        for key, tr in res.traces.items():
            writer.trace(key, tr)
        writer.figures_and_animations(
            [
                (
                    s.model,
                    s.name,
                    res.traces[f"{s.name}_rust"],
                    res.traces[f"{s.name}_mujoco-{v}"],
                    v,
                )
                for s in scenarios
                for v in variants
                if f"{s.name}_mujoco-{v}" in res.traces  # a rigid grasp has no contact run
            ],
            workers=parallel.threads(),
        )
        doc: dict[str, Any] = {
            "schema": SCHEMA,
            "suite": name,
            "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "commit": _commit(),
            "versions": {
                "dualarm": dualarm.__version__,
                "mujoco": mujoco.__version__,
                "numpy": np.__version__,
                "python": platform.python_version(),
            },
            "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count()},
            "tol_scale": float(scale),
            "controller": controller or "scenario",
            **_model_entry(scenarios),
            "scenarios": [
                {
                    "name": s.name,
                    "file": display_path(s.file),
                    "sha256": _sha256(s.file),
                    "content": scenario_content(s),
                }
                for s in scenarios
            ],
            "wall_s": 0.0,
            "summary": summary(res.checks),
            "checks": [c.to_json() for c in res.checks],
            "suspects": suspect_groups(res.checks),
            "events": {k: tr["events"] for k, tr in res.traces.items() if tr.get("events")},
            "failures": {k: tr["failure"] for k, tr in res.traces.items() if tr.get("failure")},
        }
        if spatial is not None:
            from dualarm.spatial import spatial_suite

            spatial_suite.write_artifacts(writer.tmp, *spatial)
            doc["spatial"] = {"scenarios": spatial[0]}
        return writer.commit(doc, wall_from=t0)
    except BaseException:
        writer.abort()
        raise


def _model_entry(scenarios: list[Any]) -> dict[str, Any]:
    """The report's ``model`` entry: the planar scenarios' model (none in a 3-D run)."""
    if not scenarios:
        return {}
    model = scenarios[0].model
    return {
        "model": {
            "name": model.name,
            "file": display_path(model.file),
            "sha256": _sha256(model.file) if Path(model.file).is_file() else "",
            "content": _document(model.file) or (scenario_content(scenarios[0]) or {})["model"],
        }
    }


def is_spatial_scenario(f: str | PathLike[str]) -> bool:
    """Whether file ``f`` is a 3-D scenario (a JSON object naming a ``scene``), read by the one
    reader of input files (its size cap: ``/dev/zero`` is refused, not read); a file that
    cannot be read is left to the planar loader, which names what is wrong with it."""
    from dualarm.inputs import read_json

    try:
        doc = read_json(Path(f), "scenario file")
    except (OSError, ValueError):
        return False
    return "scene" in doc


def spatial_request(args: argparse.Namespace) -> bool:
    """Whether ``dualarm validate`` was asked for the 3-D path
    (:mod:`dualarm.spatial.spatial_suite`):
    ``--suite spatial`` or ``arms``, ``--scene``, or scenarios that each name a scene (a 3-D
    scenario); planar and 3-D scenarios mixed are bad input."""
    from dualarm.spatial.spatial_suite import SUITES3

    if args.suite in SUITES3 or getattr(args, "scene", None):
        return True
    if not args.scenario:
        return False
    from dualarm.paths import scenario_path

    kinds = {
        "spatial" if is_spatial_scenario(scenario_path(f)) else "planar" for f in args.scenario
    }
    if len(kinds) > 1:
        raise ValidationError("--scenario: planar and 3-D scenarios mixed; run them apart")
    return kinds == {"spatial"}


def run_cli(args: argparse.Namespace) -> int:
    """``dualarm validate``: run, print the table, write the report (and the JUnit and
    Markdown files asked for); the exit code. Planar scenarios, 3-D ones
    (:func:`spatial_request`) or both (``--suite all``) go into one report."""
    from dualarm.isolation import load_optional

    spec = getattr(args, "controller", None)
    spatial_runs = None
    scale = tol_scale(args.tol_scale)
    variants = args.variant or ["pads", "contact"]
    mjcf_file = getattr(args, "mjcf", None)
    planar_controller = None
    spatial_states = None
    if spatial_request(args):
        from dualarm.spatial import spatial_suite

        spatial_runs, name, spatial_controller, spatial_states = spatial_suite.requested(args)
        files: list[Path] = []
        variants = []
    else:
        spatial_controller = None
        if args.scenario:
            from dualarm.paths import scenario_path

            files = [scenario_path(f) for f in args.scenario]
            name = args.suite if args.suite != "paper" else "custom"
        else:
            if args.suite not in SUITES:
                raise ValidationError(
                    f"unknown suite {args.suite!r}; expected one of {sorted(SUITES)}"
                )
            files = [MODELS / f for f in SUITES[args.suite]]
            name = args.suite
        if mjcf_file is not None:
            from dualarm.reference.mujoco_plant import load_mjcf

            load_mjcf(mjcf_file)  # a file that does not compile is bad input (exit 2)
            if len(variants) != 1:
                variants = args.variant or ["pads"]
            if len(variants) != 1:
                raise ValidationError("--mjcf: give one --variant (the variant the MJCF is)")
        # options that speak of planar runs only (a controller of the planar protocol, scaled
        # planar budgets, the user's planar MJCF): the suite then runs its planar scenarios, as
        # it did before it held the 3-D ones, and says so
        planar_only = [o for o, on in (("--controller", bool(spec)), ("--tol-scale", scale != 1.0),
                                       ("--mjcf", mjcf_file is not None)) if on]  # fmt: skip
        if not args.scenario and args.suite in WITH_SPATIAL and planar_only:
            print(f"dualarm: note: --suite {args.suite} without its 3-D scenarios: "
                  f"{', '.join(planar_only)} applies to planar scenarios (the 3-D suite: "
                  "--suite spatial)", file=sys.stderr)  # fmt: skip
        elif not args.scenario and args.suite in WITH_SPATIAL:
            from dualarm.spatial import spatial_suite

            spatial_runs = spatial_suite.shipped_runs()
            spatial_suite.checked_sides(spatial_runs)  # before any work
    scenarios = [dualarm.load_scenario(f) for f in files]
    if scenarios:
        planar_controller = load_optional(spec, scenarios[0], args.in_process)
    for s in scenarios:
        if not mjcf.contact_variant_applies(s.model) and variants == ["contact"]:
            what = "a rigid grasp" if s.model.object.rigid else f"{len(s.model.arms)} arms"
            raise ValidationError(
                f"{s.file}: {what}: the contact variant builds two arms' point contacts only "
                "(run --variant pads)"
            )
    out = Path(args.out) if args.out else default_out(name)
    check_replaceable(out, "report")  # before any work: never over a user's own folder
    from dualarm.outputs import ci

    junit = Path(args.junit) if getattr(args, "junit", None) else None
    summary_md = Path(args.summary_md) if getattr(args, "summary_md", None) else None
    if junit is not None:
        ci.check_junit_target(junit)
    if summary_md is not None:
        ci.check_markdown_target(summary_md)
    t0 = time.perf_counter()

    def progress(msg: str) -> None:
        if not args.quiet:
            print(f"{time.perf_counter() - t0:6.1f} s  {msg}", file=sys.stderr, flush=True)

    res = run_suite(
        scenarios, variants, scale, progress, mjcf_file=mjcf_file, controller=planar_controller
    )
    spatial_part = None
    if spatial_runs is not None:
        from dualarm.spatial import spatial_suite

        states = spatial_states or spatial_suite.SUITE_STATES
        sp_checks, sp_entries, sp_files = spatial_suite.run(
            spatial_runs, spatial_controller, progress, states
        )
        res.checks += sp_checks
        spatial_part = (sp_entries, sp_files)
    progress(f"[report] {out}")
    build_report(
        name, scenarios, res, scale, out, variants, t0=t0, controller=spec, spatial=spatial_part
    )
    res.wall_s = time.perf_counter() - t0
    doc = load_report(out / "report.json")
    print_table(res.checks)  # the verdict first: a JUnit or Markdown write failing below
    print(f"report: {out / 'report.html'} ({res.wall_s:.1f} s)")  # must not hide it
    if junit is not None:
        ci.write_junit(doc, junit)
    if summary_md is not None:
        ci.append_markdown(doc, summary_md, out)
    return 1 if summary(res.checks)["verdict"] == "fail" else 0


def load_report(path: Path) -> dict[str, Any]:
    """A saved report.json (:func:`dualarm.inputs.read_json`: size cap, strict JSON)."""
    from dualarm.inputs import read_json

    result: dict[str, Any] = read_json(Path(path), "dualarm report")
    return result
