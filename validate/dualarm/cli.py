"""Command line: ``dualarm validate | simulate | sweep | sensitivity | report | view | mjcf |
schema | bench | check-arm | compare-arms | arm-sensitivity | check-scene |
scene-sweep | scene-sensitivity``.

Exit codes: 0 when every gating check passes; 1 when one fails (a plant that diverges or goes
unstable in any level is such a failure, reported); 2 for bad input or an environment error
(unreadable, invalid or unknown-key file, unknown suite or variant, unwritable output, full
disk), one line on stderr naming the path and the cause; 130 when interrupted (SIGINT or
SIGTERM), outputs left as they were.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from dualarm import _core
from dualarm.errors import DualArmError, ValidationError

EXIT_OK, EXIT_FAIL, EXIT_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


def _write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (never half-written)."""
    from dualarm.outputs.staging import write_file_atomic

    write_file_atomic(path, lambda p: p.write_text(text))


def cmd_mjcf(args: argparse.Namespace) -> int:
    """Generate the MuJoCo XML of a model file for one variant."""
    import dualarm
    from dualarm.reference import mjcf

    model = dualarm.load_model(args.model)
    text = mjcf.build(model, args.variant)
    if args.output:
        _write_atomic(Path(args.output), text)
    else:
        sys.stdout.write(text)
    return EXIT_OK


def cmd_validate(args: argparse.Namespace) -> int:
    """Run a validation suite and write its report."""
    from dualarm import suite

    return suite.run_cli(args)


def cmd_check_arm(args: argparse.Namespace) -> int:
    """L1 for one real arm: the Rust spatial arm against MuJoCo on random states."""
    from dualarm.spatial import arm_check

    return arm_check.cli(args)


def schemas_names() -> tuple[Any, ...]:
    """The files ``dualarm schema`` knows (:data:`dualarm.schemas.NAMES`)."""
    from dualarm.schemas import NAMES

    return NAMES


def cmd_arm_sensitivity(args: argparse.Namespace) -> int:
    """Planted errors in real arms on a ladder of sizes: what check-arm and compare-arms
    catch and name."""
    from dualarm.outputs.staging import check_replaceable
    from dualarm.spatial import arm_sensitivity as sens

    if len(args.arm) != len(args.hand):
        raise ValueError(f"{len(args.arm)} --arm and {len(args.hand)} --hand: one hand per arm")
    for f in args.arm:
        if not Path(f).is_file():
            raise FileNotFoundError(f"{f}: no such arm file")
    sizes = sens.SIZES
    if args.sizes:
        sizes = tuple(float(x) for x in args.sizes.split(","))
        if not all(0 < x < 1 for x in sizes):
            raise ValueError(f"--sizes {args.sizes}: relative sizes in (0, 1)")
    check_replaceable(Path(args.out), "arm-sensitivity")
    doc = sens.run(
        list(zip(args.arm, args.hand, strict=True)),
        sizes,
        tuple(args.side) if args.side else sens.SIDES,
        progress=None if args.quiet else lambda m: print(m, file=sys.stderr, flush=True),
    )
    if doc["interrupted"] and not doc["rows"]:
        print(f"INTERRUPTED: no planted change finished; nothing written, {args.out} as it was")
        return EXIT_INTERRUPTED
    from dualarm.workers import deferred_signals

    with deferred_signals():  # a signal while writing: the finished changes are written first
        out = sens.write(doc, Path(args.out))
    print(sens.markdown(doc).split("At 0.1 %:")[1].strip())
    print(f"report: {out / 'arm_sensitivity.md'}")
    if doc["interrupted"]:
        print(f"INTERRUPTED: {len(doc['rows'])} finished rows written; no verdict")
        return EXIT_INTERRUPTED
    return EXIT_OK if all(v["met"] for v in doc["verdict"].values()) else EXIT_FAIL


def _retired(run: Any, args: argparse.Namespace, old: str, new: str) -> int:
    """A retired 3-D verb: ``run(args)``, then (a refusal stays one line) the note naming the
    command that replaces it; it keeps working for now."""
    rc = int(run(args))
    print(f"dualarm: note: `dualarm {old}` is now `dualarm {new}`; this name keeps working "
          "for now", file=sys.stderr)  # fmt: skip
    return rc


def cmd_check_scene(args: argparse.Namespace) -> int:
    """Two real arms and one object in 3-D: the Rust plant against MuJoCo (L1, L2): retired
    for ``dualarm validate --scene SCENE``."""
    from dualarm.spatial import scene_check

    return _retired(scene_check.cli, args, "check-scene SCENE", "validate --scene SCENE")


def cmd_scene_sweep(args: argparse.Namespace) -> int:
    """Random correct variants of a 3-D scenario: retired for ``dualarm sweep SCENARIO``."""
    from dualarm.spatial import scene_sweep

    return _retired(scene_sweep.cli, args, "scene-sweep SCENARIO", "sweep SCENARIO")


def cmd_scene_sensitivity(args: argparse.Namespace) -> int:
    """Planted errors in a scene's MuJoCo model: retired for ``dualarm sensitivity --scene``."""
    from dualarm.spatial import scene_sensitivity

    return _retired(
        scene_sensitivity.cli, args, "scene-sensitivity SCENE", "sensitivity --scene SCENE"
    )


def _not_for(args: argparse.Namespace, why: str, **defaults: Any) -> None:
    """Refuse the options given (each at a value other than its default) that this kind of
    run does not take, naming them and ``why``."""
    given = [k for k, v in defaults.items() if getattr(args, k) != v]
    if given:
        names = ", ".join("--" + k.replace("_", "-") for k in given)
        raise ValidationError(f"{names}: {why}")


def cmd_compare_arms(args: argparse.Namespace) -> int:
    """Two descriptions of one arm compared by their dynamics; what differs named."""
    from dualarm.spatial import compare_arms

    return compare_arms.cli(args)


def cmd_simulate(args: argparse.Namespace) -> int:
    """Run one scenario on one plant and save the trace (.npz or .csv, by the extension)."""
    import dualarm
    from dualarm.outputs import trace

    out = Path(args.output)
    trace.check_format(out)
    if out.is_dir():
        raise IsADirectoryError(21, "Is a directory", str(out))
    from dualarm.outputs.staging import check_writable, write_file_atomic

    check_writable(out)
    from dualarm.paths import scenario_path
    from dualarm.suite import is_spatial_scenario

    args.scenario = str(scenario_path(args.scenario))  # a shipped name, planar or 3-D
    if is_spatial_scenario(args.scenario):
        return _simulate_scene(args, out)
    s = dualarm.load_scenario(Path(args.scenario))
    from dualarm.isolation import load_optional

    controller = load_optional(args.controller, s, args.in_process)
    if args.plant == "rust":
        tr = dualarm.simulate(s, controller=controller)
    else:
        from dualarm.reference.mujoco_plant import run_mujoco

        tr = run_mujoco(s, args.variant, controller=controller)
    write_file_atomic(out, lambda p: trace.save(p, tr))
    e = tr["e"][-1] if len(tr["t"]) else [float("nan")] * 3
    print(
        f"{s.name} on {args.plant}{'' if args.plant == 'rust' else '-' + args.variant}: "
        f"{len(tr['t'])} steps, final |e_xy| = {float((e[0] ** 2 + e[1] ** 2) ** 0.5):.3e} m, "
        f"e_theta = {float(e[2]):.3e} rad"
        + _fallback_note(tr)
        + (f", FAILED: {tr['failure']}" if tr.get("failure") else "")
        + f" -> {out}"
    )
    return EXIT_FAIL if tr.get("failure") else EXIT_OK


def _fallback_note(tr: dict[str, Any]) -> str:
    """``, singular fallback in a % / b % of the periods`` (one share per arm) when the
    decomposition of an arm used its singular fallback (``docs/equations.md``: the damped
    inverse, or ``Z = N^T`` where eq. (9)'s ``Z`` loses rank), planar or 3-D; empty when it
    never did."""
    import numpy as np

    fb = np.asarray(tr.get("fallback", []), float)
    if not fb.size or not fb.any():
        return ""
    share = (100 * fb.reshape(len(fb), -1).mean(axis=0)).round(1)
    each = " / ".join(f"{x:g} %" for x in share)
    arms = " / ".join(f"arm {i + 1}" for i in range(len(share)))
    return f", singular fallback in {each} of the periods ({arms})"


def _simulate_scene(args: argparse.Namespace, out: Path) -> int:
    """``dualarm simulate`` of a 3-D scenario: the Rust plant, MuJoCo's reference model
    (``pads``) or its contact variant (started squeezed, as the realism check runs it:
    :func:`dualarm.spatial.scene_control.squeezed_start`); the trace written, as a planar
    one: a run that ends early keeps its rows, its file says why (``failure``) and the exit
    code is 1; a run that cannot start writes nothing (exit 1 naming why)."""
    import numpy as np

    from dualarm.errors import ModelError, ValidationError
    from dualarm.isolation import load_optional
    from dualarm.outputs import trace
    from dualarm.outputs.staging import write_file_atomic
    from dualarm.spatial import scene3d, scene_control

    f = str(args.scenario)
    text, scene_file = scene_control.load_scenario(args.scenario)
    sides = scene_control.Sides.same(scene3d.load_scene(scene_file))
    user = load_optional(args.controller, scene_control.setup(sides, text, f), args.in_process)
    what = args.plant if args.plant == "rust" else f"mujoco-{args.variant}"
    try:
        if args.plant == "rust":
            tr = scene_control.rust_trace(sides, text, f, user=user)
        elif args.variant == "pads":
            tr = scene_control.mujoco_trace(sides, text, f, user=user)
        else:
            start, squeezed, _ = scene_control.squeezed_start(sides, text)
            tr = scene_control.mujoco_trace(
                start, squeezed, f, loop="python", variant="contact", user=user
            )
    except DualArmError as e:
        if isinstance(e, ValidationError | ModelError):
            raise
        print(f"{args.scenario} on {what}: FAILED: {' '.join(str(e).split())} (no trace written)")
        return EXIT_FAIL
    write_file_atomic(out, lambda p: trace.save(p, tr))
    pe = tr["e"][-1] if len(tr["t"]) else [float("nan")] * 6
    print(
        f"{args.scenario} on {what}: {len(tr['t'])} periods, final |e_p| = "
        f"{float(np.linalg.norm(pe[:3])):.3e} m, |e_o| = {float(np.linalg.norm(pe[3:])):.3e} rad"
        + _fallback_note(tr)
        + (f", FAILED: {tr['failure']}" if tr.get("failure") else "")
        + f" -> {out}"
    )
    return EXIT_FAIL if tr.get("failure") else EXIT_OK


def _check_display() -> None:
    """Refuse (``OSError``, exit 2) a display GLFW cannot open: MuJoCo's viewer would end the
    whole process with exit 1 from its render thread (``could not initialize GLFW``)."""
    import os
    import warnings

    import glfw

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # glfw warns with the reason; it is said below
        errors: list[str] = []

        def said(code: int, text: str | bytes) -> None:  # bytes at run time, str in its stubs
            errors.append(text.decode(errors="replace") if isinstance(text, bytes) else text)

        glfw.set_error_callback(said)
        ok = glfw.init()
        glfw.set_error_callback(None)  # type: ignore[arg-type]  # None clears it (glfw's doc)
    if not ok:
        where = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        why = "; ".join(errors) or "GLFW could not start"
        raise OSError(
            f"dualarm view: the display {where!r} cannot be used ({why}); the report's "
            "animations show the same runs (report.html)"
        )
    glfw.terminate()


def cmd_view(args: argparse.Namespace) -> int:
    """Run a scenario's controller (or yours) on MuJoCo in ``mujoco.viewer``, real time."""
    import os

    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise OSError(
            "dualarm view needs a display and there is none (DISPLAY and WAYLAND_DISPLAY are "
            "unset); the report's animations show the same runs (report.html)"
        )
    _check_display()
    import dualarm
    from dualarm.paths import scenario_path
    from dualarm.suite import is_spatial_scenario
    from dualarm.tools import viewer

    args.scenario = str(scenario_path(args.scenario))  # a shipped name, planar or 3-D
    if is_spatial_scenario(args.scenario):
        failure = viewer.run_scene(
            Path(args.scenario),
            speed=args.speed,
            hold=not args.no_hold,
            user=args.controller,
            in_process=args.in_process,
        )
        if failure:
            print(f"{args.scenario}: run stopped: {failure}")
            return EXIT_FAIL
        return EXIT_OK
    s = dualarm.load_scenario(Path(args.scenario))
    from dualarm.isolation import load_optional

    controller = load_optional(args.controller, s, args.in_process)
    failure = viewer.run(s, args.variant, controller, speed=args.speed, hold=not args.no_hold)
    if failure:
        print(f"{s.name}: run stopped: {failure}")
        return EXIT_FAIL
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    """Re-render report.html (and the PNGs) from a report directory's JSON and traces."""
    from dualarm.outputs.report import rerender
    from dualarm.spatial.spatial_suite import spatial_drawings  # a report's 3-D part

    print(rerender(Path(args.dir), spatial_drawings))
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    """Measure the performance figures and their targets."""
    from dualarm.tools import bench

    if args.json:
        from dualarm.outputs.staging import check_writable

        check_writable(Path(args.json))  # before the bench runs, not after
    if args.sweep < 0 or args.repeats < 1:
        raise ValueError(f"--sweep = {args.sweep}, --repeats = {args.repeats}: need >= 0, >= 1")
    if args.scene_only and args.scene is None:
        raise ValueError("--scene-only needs --scene SCENARIO")
    if args.compiled_only and args.compiled is None:
        raise ValueError("--compiled-only needs --compiled LIB")
    if args.compiled is not None:
        from dualarm.controllers import Library

        Library(args.compiled)  # one that cannot load: exit 2, before the bench runs
    if (args.arm is None) != (args.hand is None) or (args.arm_only and args.arm is None):
        raise ValueError("--arm FILE and --hand NAME go together (and --arm-only needs them)")
    if not 1 <= args.arm_states <= 100000:
        raise ValueError(f"--arm-states = {args.arm_states}: need 1..100000")
    res = bench.run(
        args.repeats,
        with_suite=not args.no_suite,
        progress=lambda m: print(m, file=sys.stderr, flush=True),
        sweep=args.sweep,
        arm=(args.arm, args.hand) if args.arm else None,
        arm_only=args.arm_only,
        scene=args.scene,
        scene_only=args.scene_only,
        arm_states=args.arm_states,
        compiled=args.compiled,
        compiled_only=args.compiled_only,
    )
    bench.print_summary(res)
    if args.json:
        bench.write_json(res, Path(args.json))
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    """Perturbed samples of a scenario on both plants, aggregated into a report."""
    from dualarm.paths import scenario_path
    from dualarm.suite import is_spatial_scenario
    from dualarm.tools import sweep

    args.scenario = str(scenario_path(args.scenario))  # a shipped name, planar or 3-D
    if args.sample is not None:
        if args.samples is not None:
            raise ValidationError("--sample K runs one sample of the sweep: not with --samples")
        if args.sample < 0:
            raise ValidationError(f"--sample {args.sample}: a sample's index is >= 0")
        args.samples = 1
    if is_spatial_scenario(args.scenario):
        from dualarm.spatial import scene_sweep

        _not_for(args, "planar scenarios only (a 3-D sample perturbs its scene's arms, object and "
                 "grasp by its own ranges; every sample's verdict counts)", ranges=None,
                 max_fail_rate=0.0)  # fmt: skip
        args.samples = 100 if args.samples is None else args.samples
        args.jobs = 1 if args.jobs is None else args.jobs
        return scene_sweep.cli(args)
    if args.levels != "all":
        raise ValidationError("--levels: for a 3-D scenario only")
    args.samples = 200 if args.samples is None else args.samples
    args.jobs = 2 if args.jobs is None else args.jobs
    sweep.check_samples(args.samples)
    from dualarm.workers import worker_count  # --jobs, --threads: 1 .. the CPUs

    args.jobs = worker_count(args.jobs, "--jobs")
    args.threads = worker_count(args.threads, "--threads")
    from dualarm.outputs.staging import check_replaceable

    check_replaceable(Path(args.out), "sweep")
    import dualarm

    base = Path(args.scenario)
    base_scenario = dualarm.load_scenario(base)  # a base the loader refuses is bad input (exit 2)
    if not (0.0 <= args.max_fail_rate <= 1.0):
        raise ValueError(f"--max-fail-rate = {args.max_fail_rate}: need a fraction in [0, 1]")
    ranges = sweep.load_ranges(Path(args.ranges)) if args.ranges else None
    from dualarm.isolation import load_optional

    # one that cannot load: exit 2, before work
    load_optional(args.controller, base_scenario, args.in_process)
    sweep.pyplot()  # imported now, not on an interrupted sweep's way out
    doc = sweep.run(
        base,
        args.samples,
        args.seed,
        args.jobs,
        args.scheduler,
        ranges,
        progress=sweep.Progress(args.samples, enabled=not args.quiet),
        max_fail_rate=args.max_fail_rate,
        controller=args.controller,
        in_process=args.in_process,
        threads=args.threads,
        only=args.sample,
    )
    return sweep.finish(doc, Path(args.out))


def cmd_sensitivity(args: argparse.Namespace) -> int:
    """Planted parameter errors on a ladder of sizes: what the gate catches and names."""
    from dualarm import suite
    from dualarm.paths import MODELS, scenario_path
    from dualarm.tools import sensitivity

    if args.scene:
        from dualarm.spatial import scene_sensitivity

        _not_for(args, "planar scenarios only, not with --scene", classes=None, side=None,
                 sizes=None, jobs=2)  # fmt: skip
        if len(args.scenario) > 1:
            raise ValidationError("--scenario: one 3-D scenario with --scene (its L3 stage)")
        args.scenario = args.scenario[0] if args.scenario else None
        if args.out == str(Path("reports") / "sensitivity"):
            args.out = str(Path("reports") / "scene_sensitivity")
        return scene_sensitivity.cli(args)
    _not_for(args, "with --scene only (a 3-D scene's planted errors)", size=1e-3, arms="0")
    files = [scenario_path(f) for f in args.scenario] or [MODELS / f for f in suite.SUITES["paper"]]
    for f in files:
        if not f.is_file():
            raise FileNotFoundError(f"{f}: no such scenario file")
    classes = sensitivity.CLASSES
    if args.classes:
        want = [c.strip() for c in args.classes.split(",")]
        known = {c for c, _ in classes}
        bad = [c for c in want if c not in known]
        if bad:
            raise ValueError(f"--classes: unknown {bad}; expected some of {sorted(known)}")
        classes = [c for c in classes if c[0] in want]
    sizes = tuple(float(x) for x in args.sizes.split(",")) if args.sizes else sensitivity.SIZES
    from dualarm.outputs.staging import check_replaceable

    check_replaceable(Path(args.out), "sensitivity")
    from dualarm.workers import worker_count

    args.jobs = worker_count(args.jobs, "--jobs")
    doc = sensitivity.run(
        files,
        classes,
        tuple(args.side) if args.side else sensitivity.SIDES,
        sizes,
        args.jobs,
        progress=None if args.quiet else lambda m: print(m, file=sys.stderr, flush=True),
    )
    from dualarm.workers import deferred_signals

    with deferred_signals():  # a signal while writing: the finished cases are written first
        out = sensitivity.write(doc, Path(args.out))
    sensitivity.print_summary(doc)
    print(f"report: {out / 'sensitivity.md'}")
    if doc["interrupted"]:
        print(f"INTERRUPTED: {len(doc['cases'])} of {doc['cases_requested']} cases written")
        return EXIT_INTERRUPTED
    return EXIT_OK


def cmd_schema(args: argparse.Namespace) -> int:
    """Print (or write) the JSON Schema of one of the project's file kinds."""
    import json

    from dualarm import schemas

    text = json.dumps(schemas.json_schema(args.name), indent=2, sort_keys=True) + "\n"
    if args.output:
        _write_atomic(Path(args.output), text)
    else:
        sys.stdout.write(text)
    return EXIT_OK


class _HelpWithDefaults(argparse.HelpFormatter):
    """Help that states every option's default (unless the text already says it)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or action.default is None or action.default is False:
            return text
        if action.default == [] or action.default == argparse.SUPPRESS:
            return text
        return f"{text} (default: %(default)s)".strip()


def _controller_args(p: argparse.ArgumentParser, where: str) -> None:
    """``--controller`` and ``--in-process`` of a command that runs a controller."""
    p.add_argument(
        "--controller",
        default=None,
        help=f"run your own controller {where}: module:Class or file.py:Class (step(t, x, v, "
        "F) -> tau; README 'Bring your own controller'), or a compiled library path/libname.so "
        "(C ABI, docs/compiled_controllers.md); in a process of its own",
    )
    p.add_argument(
        "--in-process",
        action="store_true",
        help="a compiled --controller library you trust: run it in this process, on the native "
        "loop (fast; a crash of the library is then this command's)",
    )


def _out_folder(text: str) -> str:
    """``--out``: a folder path; an empty one is bad usage (it was taken as 'not given')."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path: give a folder")
    return text


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``dualarm`` command."""
    from dualarm import __version__

    fmt = _HelpWithDefaults
    p = argparse.ArgumentParser(
        prog="dualarm",
        description=__doc__.splitlines()[0],
        formatter_class=fmt,
        epilog="exit codes: 0 pass; 1 a gating check failed; 2 bad input or environment error "
        "(one line naming the path and the cause); 130 interrupted (SIGINT, SIGTERM)",
    )
    p.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    p.add_argument("--version", action="version", version=f"dualarm {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    _add = sub.add_parser

    def add_parser(name: str, **kw: Any) -> argparse.ArgumentParser:
        return _add(name, formatter_class=fmt, **kw)

    sub.add_parser = add_parser  # type: ignore[method-assign]  # every subcommand's formatter

    g = sub.add_parser("mjcf", help="generate the MuJoCo XML of a model file")
    g.add_argument("model", help="model JSON file (models/*.json)")
    g.add_argument("--variant", choices=("pads", "contact"), default="pads", help="MJCF variant")
    g.add_argument("-o", "--output", help="output file (default: stdout)")
    g.set_defaults(func=cmd_mjcf)

    v = sub.add_parser("validate", help="run a validation suite and write a report")
    v.add_argument(
        "--suite",
        default="paper",
        help="paper | rigid | three (planar: three arms) | all (paper + rigid + spatial) | "
        "spatial (3-D) | arms (3-D: three arms, two from one robot file)",
    )
    v.add_argument("--scene", default=None, help="3-D: the scene file the --scenario files run on")
    v.add_argument(
        "--scenario",
        action="append",
        default=[],
        help="scenario file(s) to run instead of the suite",
    )
    v.add_argument(
        "--variant",
        action="append",
        choices=("pads", "contact"),
        default=[],
        help="MJCF variant(s) to run (default: both; pads only with --mjcf)",
    )
    v.add_argument(
        "--out", type=_out_folder, default=None, help="report directory (default reports/<suite>)"
    )
    v.add_argument(
        "--tol-scale",
        type=float,
        default=None,
        help="scale every budget (default: 1, or $DUALARM_TOL_SCALE)",
    )
    v.add_argument(
        "--mjcf",
        default=None,
        help="run every level against this MuJoCo model (yours, named as the generator names "
        "its elements) instead of the generated one; default variant pads",
    )
    _controller_args(v, "on both plants instead of the scenario's")
    v.add_argument("--junit", default=None, help="also write JUnit XML here (one case per check)")
    v.add_argument(
        "--summary-md",
        default=None,
        help="append a Markdown summary here (e.g. $GITHUB_STEP_SUMMARY)",
    )
    v.add_argument("--quiet", action="store_true", help="no progress lines")
    v.set_defaults(func=cmd_validate)

    s = sub.add_parser("simulate", help="run one scenario on one plant, save the trace")
    s.add_argument("scenario", help="scenario JSON file")
    s.add_argument("--plant", choices=("rust", "mujoco"), default="rust", help="plant to run")
    s.add_argument(
        "--variant", choices=("pads", "contact"), default="pads", help="MJCF variant (MuJoCo)"
    )
    _controller_args(s, "instead of the scenario's")
    s.add_argument(
        "-o",
        "--output",
        required=True,
        help="trace file: .npz (arrays, names, units) or .csv (named columns)",
    )
    s.set_defaults(func=cmd_simulate)

    b = sub.add_parser("bench", help="measure loop costs and ratios against their targets")
    b.add_argument("--json", help="write the figures to this file")
    b.add_argument("--repeats", type=int, default=7, help="interleaved repeats (medians)")
    b.add_argument("--no-suite", action="store_true", help="skip timing the validate suite")
    b.add_argument(
        "--sweep",
        type=int,
        default=0,
        help="also time a sweep of this many samples per controller, native vs Python loop",
    )
    b.add_argument(
        "--arm",
        help="also time a real arm's J, J_dot q_dot, M and h: Rust against MuJoCo's C "
        "functions (and Pinocchio where installed); an MJCF or URDF file",
    )
    b.add_argument("--hand", help="the arm's hand: a site or body name (with --arm)")
    b.add_argument("--arm-only", action="store_true", help="time the arm alone")
    b.add_argument("--scene", help="a 3-D scenario: time its coupled loop and both plants")
    b.add_argument("--scene-only", action="store_true", help="time the 3-D scenario alone")
    b.add_argument("--arm-states", type=int, default=200, help="random states per pass (--arm)")
    b.add_argument(
        "--compiled",
        help="also time a compiled controller library (C ABI): its call in this process on "
        "the native loop and through its isolation host, beside the built-in controller",
    )
    b.add_argument("--compiled-only", action="store_true", help="time the library alone")
    b.set_defaults(func=cmd_bench)

    w = sub.add_parser("sweep", help="perturbed samples of a scenario on both plants")
    w.add_argument("scenario", help="base scenario file: planar, or 3-D (its scene key "
                   "names the scene)")  # fmt: skip
    w.add_argument(
        "--samples", type=int, help="number of samples (default: 200; a 3-D scenario: 100)"
    )
    w.add_argument("--seed", type=int, default=0, help="seed of the sample generator")
    w.add_argument("--sample", type=int, metavar="K", help="run sample K of the sweep of --seed "
                   "alone (its index in sweep.json): the same changes, checks and values as in "
                   "the whole sweep")  # fmt: skip
    w.add_argument(
        "--jobs",
        type=int,
        help="parallel worker processes (default: 2; a 3-D scenario: 1, each sample's five "
        "plays in threads)",
    )
    w.add_argument("--levels", choices=("all", "l2", "l3"), default="all",
                   help="3-D: L2 and L3 + L4 (all), or one of them")  # fmt: skip
    w.add_argument(
        "--threads",
        type=int,
        default=1,
        help="samples in this many threads of one process instead of --jobs processes",
    )
    w.add_argument("--scheduler", help="Dask scheduler address tcp://HOST:PORT (optional; a "
                   "3-D scenario's workers must see its files at the same paths)")  # fmt: skip
    w.add_argument(
        "--ranges",
        help="perturbation ranges file (default sweep_ranges.json; "
        "sweep_ranges_rigid.json for a rigid-grasp model)",
    )
    w.add_argument(
        "--out", type=_out_folder, default=str(Path("reports") / "sweep"), help="output folder"
    )
    w.add_argument(
        "--max-fail-rate",
        type=float,
        default=0.0,
        help="exit 1 when more than this fraction of samples has a gating failure",
    )
    _controller_args(w, "on every sample")
    w.add_argument("--quiet", action="store_true", help="no progress bar")
    w.set_defaults(func=cmd_sweep)

    n = sub.add_parser(
        "sensitivity", help="planted model errors: the smallest caught and whether it is named"
    )
    n.add_argument(
        "--scenario",
        action="append",
        default=[],
        help="scenario file(s) (default: the paper suite)",
    )
    n.add_argument(
        "--out",
        type=_out_folder,
        default=str(Path("reports") / "sensitivity"),
        help="output folder",
    )
    n.add_argument(
        "--scene",
        help="a 3-D scene (file or shipped name): planted 0.1 %% errors "
        "in its MuJoCo model, caught and named at L2? (--scenario: its L3 stage)",
    )
    n.add_argument("--size", type=float, default=1e-3, help="3-D: relative size of each change")
    n.add_argument("--arms", default="0", help="3-D: arms whose parameters are planted: 0, 1, "
                   "0,1, 0,1,2 (indices of the scene's arms)")  # fmt: skip
    n.add_argument("--classes", help="comma-separated parameter classes (default: all)")
    n.add_argument("--side", action="append", choices=("mjcf", "rust"), help="default: both")
    n.add_argument("--sizes", help="comma-separated relative sizes (default 1e-4,1e-3,1e-2)")
    n.add_argument("--jobs", type=int, default=2, help="parallel worker processes")
    n.add_argument("--quiet", action="store_true", help="no progress lines")
    n.set_defaults(func=cmd_sensitivity)

    c = sub.add_parser("schema", help="print the JSON Schema of a file kind")
    c.add_argument("name", choices=schemas_names())
    c.add_argument("-o", "--output", help="output file (default: stdout)")
    c.set_defaults(func=cmd_schema)

    vw = sub.add_parser(
        "view", help="watch a scenario on MuJoCo in mujoco.viewer (needs a display)"
    )
    vw.add_argument("scenario", help="scenario JSON file")
    vw.add_argument("--variant", choices=("pads", "contact"), default="pads", help="MJCF variant")
    _controller_args(vw, "instead of the scenario's")
    vw.add_argument("--speed", type=float, default=1.0, help="playback speed (1 = real time)")
    vw.add_argument("--no-hold", action="store_true", help="close the window when the run ends")
    vw.set_defaults(func=cmd_view)

    a = sub.add_parser(
        "check-arm",
        help="L1 for a real arm (MJCF or URDF): the Rust spatial arm against MuJoCo",
    )
    a.add_argument("file", help="MJCF or URDF file MuJoCo compiles")
    a.add_argument("--hand", required=True, help="the hand: a site or body name")
    a.add_argument("--states", type=int, default=1000, help="random states compared")
    a.add_argument("--seed", type=int, default=0, help="seed of the states")
    a.add_argument("--base", help="base pose in the world: x,y,z,qw,qx,qy,qz")
    a.add_argument("--out", type=_out_folder, help="write arm_check.json into this folder")
    a.add_argument("--junit", help="also write JUnit XML here (one case per quantity)")
    a.set_defaults(func=cmd_check_arm)

    ca = sub.add_parser(
        "compare-arms", help="two descriptions of one arm: their dynamics, and what differs"
    )
    ca.add_argument("a", help="the reference file (MJCF or URDF)")
    ca.add_argument("b", help="the other description of the same arm")
    ca.add_argument("--hand", required=True, help="the hand in A (a site or body name)")
    ca.add_argument("--hand-b", help="the hand in B, when named otherwise")
    ca.add_argument("--states", type=int, default=40, help="random states compared")
    ca.add_argument("--seed", type=int, default=0, help="seed of the states")
    ca.add_argument(
        "--rtol", type=float, default=1e-12, help="largest relative difference that passes"
    )
    ca.set_defaults(func=cmd_compare_arms)

    cs = sub.add_parser(
        "check-scene",
        help="two real arms holding one object in 3-D: the Rust plant against MuJoCo (L1, L2)",
    )
    cs.add_argument("scene", help="scene file (docs/scenes.md), or a shipped scene's name")
    cs.add_argument("--states", type=int, default=1000, help="random states of the L1 checks")
    cs.add_argument("--duration", type=float, default=0.05, help="L2 free-motion run, s")
    cs.add_argument("--seed", type=int, default=0, help="seed of the states")
    cs.add_argument("--out", type=_out_folder, help="write scene_check.json into this folder")
    cs.add_argument("--junit", help="also write JUnit XML here")
    cs.set_defaults(func=cmd_check_scene)

    ss = sub.add_parser(
        "scene-sweep",
        help="random correct variants of a 3-D scenario and its scene through L3 and L4",
    )
    ss.add_argument("scenario", help="3-D scenario file (its scene key names the scene)")
    ss.add_argument("--samples", type=int, default=100, help="number of samples")
    ss.add_argument("--seed", type=int, default=0, help="seed of the samples")
    ss.add_argument("--jobs", type=int, default=1, help="worker processes (each sample also "
                    "runs its five plays in threads)")  # fmt: skip
    ss.add_argument(
        "--out",
        type=_out_folder,
        default=str(Path("reports") / "scene_sweep"),
        help="output folder",
    )
    ss.add_argument("--levels", choices=("all", "l2", "l3"), default="all",
                    help="L2 and L3 + L4 (all), or one of them")  # fmt: skip
    _controller_args(ss, "on every sample")
    ss.add_argument("--quiet", action="store_true", help="no progress lines")
    ss.set_defaults(func=cmd_scene_sweep)

    sn = sub.add_parser(
        "scene-sensitivity",
        help="planted 0.1 %% errors in a scene's MuJoCo model: caught and named at L2?",
    )
    sn.add_argument("scene", help="scene file, or a shipped scene's name")
    sn.add_argument("--size", type=float, default=1e-3, help="relative size of each change")
    sn.add_argument("--arms", default="0", help="arms whose parameters are planted: 0, 1, 0,1, "
                    "0,1,2 (indices of the scene's arms)")  # fmt: skip
    sn.add_argument("--scenario", help="3-D scenario of the L3 stage (default: the scene's "
                    "<scene>_rac.json beside it), cut to 1 s")  # fmt: skip
    sn.add_argument("--out", type=_out_folder, default=str(Path("reports") / "scene_sensitivity"),
                    help="folder for scene_sensitivity.json and .md")  # fmt: skip
    sn.add_argument("--quiet", action="store_true", help="no progress lines")
    sn.set_defaults(func=cmd_scene_sensitivity)

    asn = sub.add_parser(
        "arm-sensitivity",
        help="planted errors in real arms: the smallest size check-arm and compare-arms catch",
    )
    asn.add_argument("--arm", action="append", required=True, help="an MJCF or URDF file")
    asn.add_argument("--hand", action="append", required=True, help="its hand (one per --arm)")
    asn.add_argument(
        "--sizes", help="relative sizes, comma-separated (default 1e-12 .. 1e-2, decades)"
    )
    asn.add_argument("--side", action="append", choices=("reading", "file"), help="one side")
    asn.add_argument(
        "--out", type=_out_folder, required=True, help="folder for arm_sensitivity.json and .md"
    )
    asn.add_argument("--quiet", action="store_true", help="no progress lines")
    asn.set_defaults(func=cmd_arm_sensitivity)

    r = sub.add_parser("report", help="re-render a report's HTML from its JSON and traces")
    r.add_argument("dir", help="report directory (reports/<suite>)")
    r.set_defaults(func=cmd_report)
    return p


class Terminated(KeyboardInterrupt):
    """SIGTERM, turned into an interruption so that every writer cleans up on the way out."""


#: The signals the running command received, first first. A handler's exception can surface
#: as another one: an import it interrupted fails with ImportError ("initialization failed"),
#: a Rust call it interrupted with a panic. Whatever a command raises after a signal came is
#: the interruption (exit 130), never an internal error.
_RECEIVED: list[str] = []


def _on_sigterm(signum: int, frame: object) -> None:
    _RECEIVED.append("SIGTERM")
    _core.cancel(True)
    raise Terminated()


def _on_sigint(signum: int, frame: object) -> None:
    _RECEIVED.append("SIGINT")
    _core.cancel(True)
    raise KeyboardInterrupt


# Each handler also raises the native runs' cancel flag (``dualarm._core.cancel``): every run
# going on or started later, in any thread, stops at its next poll. The handler's own exception
# can be swallowed by the code it interrupted: raised while numpy.random's compiled module was
# being imported, a KeyboardInterrupt vanished and a sweep ran on (1 stop in 5 to 12 under a
# CPU hog); the flag still ends the command within moments. ``main`` lowers it on the way out.


#: Seconds a command may take to end after SIGINT or SIGTERM while a compiled controller runs
#: in its process (``--in-process``) before :func:`_watchdog` ends it.
IN_PROCESS_GRACE_S = 3.0


def _watchdog(grace: float = IN_PROCESS_GRACE_S) -> Any:
    """``--in-process``: a compiled library runs in this process and may never return from a
    call, and while it does the handlers above cannot run (Python runs them between bytecodes
    of the main thread). CPython's C-level handler still writes the signal's number to the
    wake-up pipe; this thread then ends the process with exit 130 and the INTERRUPTED line
    when the command has not ended ``grace`` s later (nothing is half-written: outputs are
    staged and renamed into place only after a run). Returns the undo (restores the wake-up
    fd, ends the thread)."""
    import os
    import signal
    import threading

    rd, wr = os.pipe()
    os.set_blocking(wr, False)
    old = signal.set_wakeup_fd(wr, warn_on_full_buffer=False)
    done = threading.Event()

    def watch() -> None:
        try:
            got = os.read(rd, 1)
        except OSError:
            return
        if not got or done.wait(grace):
            return
        what = "terminated (SIGTERM)" if got[0] == signal.SIGTERM else "interrupted (SIGINT)"
        line = (f"dualarm: INTERRUPTED: {what}; the compiled controller did not return within "
                f"{grace:g} s; no verdict, outputs left as they were\n")  # fmt: skip
        os.write(2, line.encode())
        os._exit(EXIT_INTERRUPTED)

    thread = threading.Thread(target=watch, name="dualarm-in-process-watchdog", daemon=True)
    thread.start()

    def undo() -> None:
        done.set()
        signal.set_wakeup_fd(old)
        os.close(wr)  # the reader sees the end of the pipe and returns
        thread.join(timeout=5)
        os.close(rd)

    return undo


def _one_line(e: BaseException) -> str:
    """An error as one line naming the path and the cause."""
    if isinstance(e, OSError) and e.filename is not None:
        cause = e.strerror or type(e).__name__
        return f"{e.filename}: {cause}"
    return " ".join(str(e).split()) or type(e).__name__


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``dualarm`` console script; returns the exit code (module doc):
    0 pass, 1 a gating check failed, 2 bad input or an environment error (one line on
    stderr naming the path and the cause; ``--debug`` adds the traceback), 130 interrupted
    (SIGINT or SIGTERM; outputs are left as they were)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # argparse exits 2 on bad usage, 0 on --help
        return int(e.code or 0)
    debug = bool(getattr(args, "debug", False))
    import signal
    import threading

    previous: dict[int, Any] = {}
    _RECEIVED.clear()
    undo_watchdog = None
    if threading.current_thread() is threading.main_thread():
        previous[signal.SIGTERM] = signal.signal(signal.SIGTERM, _on_sigterm)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:  # not if ignored
            previous[signal.SIGINT] = signal.signal(signal.SIGINT, _on_sigint)
        if getattr(args, "in_process", False) and getattr(args, "controller", None):
            undo_watchdog = _watchdog()
    try:
        return int(args.func(args))
    except BaseException as e:
        if isinstance(e, KeyboardInterrupt) or (_RECEIVED and not isinstance(e, SystemExit)):
            # the first signal says which (a native run it cancelled ends in KeyboardInterrupt)
            term = isinstance(e, Terminated) or (bool(_RECEIVED) and _RECEIVED[0] == "SIGTERM")
            what = "terminated (SIGTERM)" if term else "interrupted (SIGINT)"
            print(
                f"dualarm: INTERRUPTED: {what}; no verdict, outputs left as they were",
                file=sys.stderr,
            )
            return EXIT_INTERRUPTED
        if debug or not isinstance(e, Exception):
            raise
        if isinstance(e, (DualArmError, ValueError, OSError)):
            print(f"dualarm: error: {_one_line(e)}", file=sys.stderr)
            return EXIT_INPUT
        # a bug: still one line, and an exit code that says "not a pass"
        print(
            f"dualarm: internal error ({type(e).__name__}: {_one_line(e)}); "
            "run with --debug for the traceback",
            file=sys.stderr,
        )
        return EXIT_INPUT
    finally:
        if undo_watchdog is not None:
            undo_watchdog()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if _RECEIVED:
            _core.cancel(False)  # a later command in this process may run again


def entry() -> int:
    """The ``dualarm`` console script, ``python -m dualarm`` and ``python -m dualarm.cli``:
    :func:`main`; after an interruption (130) a second Ctrl-C or SIGTERM is ignored while the
    interpreter shuts down (Python restores the signals' original dispositions there, and a
    signal then killed the process: exit -2 instead of the 130 already decided; measured
    once in a loaded fresh clone, two SIGINTs 0.3 s apart). A MuJoCo compile the signal left
    running gets :data:`COMPILE_GRACE_S` to finish before the interpreter shuts down; one that
    takes longer (a huge user file) is left to the operating system: the process ends at once
    (``os._exit``, streams flushed; every output was staged and renamed into place or removed
    on the way out of :func:`main`), since a compile returning into a shutting-down interpreter
    crashed it (:data:`dualarm.workers._COMPILES`)."""
    code = main()
    if code == EXIT_INTERRUPTED:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
    from dualarm.workers import wait_for_compiles

    if not wait_for_compiles(COMPILE_GRACE_S):
        import os

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


#: Seconds :func:`entry` waits for a MuJoCo compile a signal left running (most take
#: milliseconds; the promise is an exit within 5 s of the signal).
COMPILE_GRACE_S = 1.5


if __name__ == "__main__":
    sys.exit(entry())
