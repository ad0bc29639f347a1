"""``dualarm bench``: the figures users wait on, measured in one run, as medians and ratios.

On the paper RAC scenario (pads variant, RK4, one physics step per 1 ms period, the same
model and flags for every MuJoCo figure):

- ``mujoco_step_us``: a bare MuJoCo loop from Python, ``ctrl`` set and ``mj_step`` only, with
  MuJoCo's profiling-timer callback as ``import mujoco`` leaves it;
- ``c_bare_step_us``: the same steps in a C loop (Rust calling ``mj_step`` of the same
  library on the same model, :func:`dualarm._core.mujoco_bare_steps`) with the profiling timer
  cleared, as the native loop runs: the floor of any loop that calls ``mj_step``;
  ``c_bare_timer_step_us``: the same with the timer left on (its cost is the difference);
- ``coupled_step_us``: the harness's own loop (:func:`dualarm.reference.mujoco_plant.run_mujoco`,
the
  native loop: Rust controller, lagged sensor, recording), loop time only;
  ``coupled_python_step_us``: the same run through the Python reference loop;
- ``threads2_speedup``: throughput of two coupled runs in two threads (one process, GIL
  released) over one run at a time, wall time;
- ``rust_plant_step_us``: the Rust closed chain alone (RK4 period + contact forces), replaying
  the run's torques; ``rust_loop_step_us`` the full Rust loop of ``simulate``;
- ``controller_step_us``: one controller step for both arms (Rust, replaying measurements);
- ``suite_wall_s`` and ``suite_peak_mb``: ``dualarm validate --suite paper`` (both controllers,
  both variants, the converged reference, reports with plots) in a child process, wall time and
  peak RSS;
- with ``--arm FILE --hand NAME`` (a real arm, MJCF or URDF; :mod:`dualarm.spatial.arms`), per
  evaluation of what a controller needs each period (the hand pose, ``J``, ``J_dot q_dot``,
  ``M`` with armature, ``h`` with gravity) on ``--arm-states`` random states within the joint
  ranges: ``arm_rust_terms_us``, the Rust core's one pass (``SpatialArm.terms``, a loop in Rust
  with the GIL released); ``arm_mujoco_terms_us``, MuJoCo's own C functions for the same
  quantities through the package's library in a C loop (``mj_kinematics``, ``mj_comPos``,
  ``mj_makeM``, ``mj_fullM``, ``mj_comVel``, ``mj_rne``, ``mj_jacSite``/``mj_jacBody``,
  ``mj_jacDot``; :func:`dualarm._core.mujoco_arm_terms`); ``arm_rust_over_mujoco`` (target
  <= 1: the core must not be slower than MuJoCo at what it exists to compute); and, where
  Pinocchio is installed and loads the file, ``arm_pinocchio_terms_us`` (``crba``,
  ``nonLinearEffects``, ``computeFrameJacobian``, ``forwardKinematics`` at zero acceleration
  and the frame's classical acceleration), called from a Python loop, so it carries about a
  microsecond of call overhead per function: beside the others, not gated. Both gated sides
  are first checked to compute the same values (``arm_terms_agree``, relative to each
  quantity's scale); MuJoCo's ``mj_kinematics`` also places every geom and site of the file,
  which is part of its cost of the pose;
- with ``--compiled LIB`` (a compiled controller library, C ABI;
  ``examples/rust_controller`` is the built-in RAC behind it, so the differences are the ABI's
  cost): ``compiled_builtin_coupled_step_us`` and ``compiled_in_process_coupled_step_us``, the
  native MuJoCo loop's period (thread CPU time) with the built-in controller and with the
  library called in this process (``--in-process``), and their ratio
  ``compiled_in_process_over_builtin``; ``compiled_host_call_us``, one ``step`` through the
  isolation host (the vectors down a pipe, the host's call, the torques back), and
  ``compiled_python_call_us``, the same library's ``step`` called from Python in this process,
  both wall time per call (the host's work is another process's CPU), medians of ``--repeats``
  batches of 2000 calls interleaved;
- with ``--sweep N``: ``sweep_speedup``, a sweep of ``N`` samples of each controller (every
  level, the same physics substeps) through the native loop in two threads of one process
  against the same samples through the Python loop, one run at a time in one process
  (``sweep_speedup_vs_processes``: against the Python loop in two worker processes), with
  ``sweep_same_results`` whether every sample's checks came out identical.

The loop figures are thread CPU time (``time.thread_time``: another process on the shared
machine does not count), each the median of ``--repeats`` (default 7) runs of the variants
interleaved in one process, with their ratios from the same run; the thread and sweep figures
are wall time (parallelism is what they measure), medians of the same repeats.
``profiling_timer_active`` says whether MuJoCo's profiling-timer callback ``mjcb_time`` was set
(``import mujoco`` sets one inside the library, which ``mujoco.get_mjcb_time()`` does not
report; the native loop clears it for its runs and restores it).
"""

from __future__ import annotations

from collections.abc import Callable
from os import PathLike
from typing import TYPE_CHECKING, Any, TextIO

if TYPE_CHECKING:
    from dualarm._core import Scenario

import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import mujoco
import numpy as np

import dualarm
from dualarm import _core
from dualarm.paths import MODELS
from dualarm.reference import mjcf
from dualarm.reference.mujoco_plant import run_mujoco

TARGETS = {
    "coupled_over_c_bare": ("<=", 1.20),
    "threads2_speedup": (">=", 1.8),
    "sweep_speedup": (">=", 2.0),
    "mujoco_over_rust_plant": (">=", 5.0),
    "controller_step_us": ("<=", 1.0),
    "arm_rust_over_mujoco": ("<=", 1.0),
    "scene_coupled_over_c_bare": ("<=", 1.20),
    "scene_rust_plant_over_c_bare": ("<", 1.0),
    "suite_wall_s": ("<=", 6.0),
    "suite_peak_mb": ("<=", 500.0),
}


def _whole(tr: dict[str, Any], plant: str) -> None:
    """Refuse a timed 3-D run that stopped early (its time per step would be a partial run's):
    a :class:`~dualarm.errors.SimulationError` naming the plant and why."""
    if tr.get("failure"):
        from dualarm.errors import SimulationError

        raise SimulationError(f"the timed 3-D run on the {plant} plant stopped: {tr['failure']}")


def _pads_model(scenario: Scenario) -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mjcf.compile_model(scenario.model, "pads")[0]
    m.opt.timestep = scenario.dt
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    return m, d


def bare_mujoco_step_s(scenario: Scenario, steps: int) -> float:
    """Thread CPU seconds per ``mj_step`` of the pads model from a Python loop (ctrl held)."""
    m, d = _pads_model(scenario)
    tau = np.zeros(m.nu)
    t0 = time.thread_time()
    for _ in range(steps):
        d.ctrl[:] = tau
        mujoco.mj_step(m, d)
    return (time.thread_time() - t0) / steps


def c_bare_step_s(scenario: Scenario, steps: int, clear_timer: bool = True) -> float:
    """Thread CPU seconds per ``mj_step`` of the same model in a C loop (Rust calling the
    mujoco package's library; zero controls), the profiling timer cleared or not."""
    m, d = _pads_model(scenario)
    t0 = time.thread_time()
    _core.mujoco_bare_steps(m, d, steps, clear_timer)
    return (time.thread_time() - t0) / steps


def _pinocchio_terms(
    path: Path, hand: str, n: int
) -> tuple[Callable[[np.ndarray, np.ndarray], None] | None, str]:
    """A callable ``(q, qd) -> None`` evaluating Pinocchio's counterparts of the arm's terms,
    or ``(None, reason)`` when Pinocchio is absent or cannot load the file."""
    try:
        import pinocchio as pin
    except ImportError:
        return None, "pinocchio is not installed"
    try:
        build = pin.buildModelFromUrdf if path.suffix == ".urdf" else pin.buildModelFromMJCF
        built = build(str(path))
        model = built[0] if isinstance(built, tuple) else built
        if model.nq != n or model.nv != n or not model.existFrame(hand):
            return None, f"pinocchio reads {model.nq} joints or no frame {hand!r}"
        data = model.createData()
        fid = model.getFrameId(hand)
    except Exception as e:  # noqa: BLE001 - Pinocchio's own refusal, reported as a reason
        return None, f"pinocchio cannot load the file: {str(e).splitlines()[0][:120]}"
    zero = np.zeros(n)
    frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def evaluate(q: np.ndarray, qd: np.ndarray) -> None:
        pin.crba(model, data, q)
        pin.nonLinearEffects(model, data, q, qd)
        pin.computeFrameJacobian(model, data, q, fid, frame)
        pin.forwardKinematics(model, data, q, qd, zero)
        pin.getFrameClassicalAcceleration(model, data, fid, frame)

    return evaluate, ""


def arm_figures(
    path: str | PathLike[str],
    hand: str,
    repeats: int,
    count: int = 200,
    passes: int = 50,
    progress: Callable[[str], object] = print,
) -> dict[str, Any]:
    """The arm figures of the module doc: medians over ``repeats`` interleaved runs of
    ``passes`` passes over ``count`` random states."""
    from dualarm.spatial import arms
    from dualarm.spatial.arms import random_states

    path = Path(path)
    m = arms.compile_model(path)
    arm = arms.read_arm(m, hand, str(path))
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    d.qvel[:] = 0.0
    info = arm.info
    qs, qds = zip(*random_states(arm, count, seed=11), strict=True)
    q, qd = np.array(qs), np.array(qds)
    obj = mujoco.mjtObj
    if arm.hand_kind == "site":
        site = mujoco.mj_name2id(m, obj.mjOBJ_SITE, hand)
        body = int(m.site_bodyid[site])
    else:
        site, body = -1, mujoco.mj_name2id(m, obj.mjOBJ_BODY, hand)
    qadr, dof = list(info["qpos"]), list(info["dof"])

    def mujoco_terms(p: int) -> Any:
        return _core.mujoco_arm_terms(m, d, qadr, dof, site, body, q, qd, p)

    # the same quantities on both sides, at the last state
    ours, ref = arm.terms_loop(q, qd, 1), mujoco_terms(1)
    pairs = {
        "M": (ours["M"], ref["M"][np.ix_(dof, dof)]),
        "h": (ours["h"], ref["h"][dof]),
        "J": (ours["J"], ref["J"][:, dof]),
        "Jdot_qd": (ours["Jdot_qd"], ref["Jdot_qd"]),
    }
    agree = max(
        float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b))))) for a, b in pairs.values()
    )
    if not agree <= 1e-12:
        raise RuntimeError(f"{path}: the Rust and MuJoCo terms differ by {agree:.2e} (relative)")
    pin_eval, pin_reason = _pinocchio_terms(path, hand, arm.n)
    samples: dict[str, list[float]] = {"rust": [], "mujoco": [], "pinocchio": []}
    per = passes * count
    for r in range(repeats):
        progress(f"[bench] arm repeat {r + 1}/{repeats}: Rust, MuJoCo (C), Pinocchio")
        t0 = time.thread_time()
        arm.terms_loop(q, qd, passes)
        samples["rust"].append((time.thread_time() - t0) / per)
        t0 = time.thread_time()
        mujoco_terms(passes)
        samples["mujoco"].append((time.thread_time() - t0) / per)
        if pin_eval is not None:
            t0 = time.thread_time()
            for k in range(count):
                pin_eval(q[k], qd[k])
            samples["pinocchio"].append((time.thread_time() - t0) / count)
    med = {k: statistics.median(v) * 1e6 for k, v in samples.items() if v}
    out = {
        "arm_file": str(path),
        "arm_hand": hand,
        "arm_joints": arm.n,
        "arm_bodies": int(m.nbody),
        "arm_geoms": int(m.ngeom),
        "arm_terms_agree": agree,
        "arm_rust_terms_us": med["rust"],
        "arm_mujoco_terms_us": med["mujoco"],
        "arm_rust_over_mujoco": med["rust"] / med["mujoco"],
    }
    if "pinocchio" in med:
        out["arm_pinocchio_terms_us"] = med["pinocchio"]
    else:
        out["arm_pinocchio_not_measured"] = pin_reason
    return out


def threads2_speedup(scenario: Scenario) -> float:
    """Wall-time throughput of two coupled native runs in two threads over one run alone."""
    t0 = time.perf_counter()
    run_mujoco(scenario, "pads", loop="native")
    one = time.perf_counter() - t0
    ths = [
        threading.Thread(target=run_mujoco, args=(scenario, "pads"), kwargs={"loop": "native"})
        for _ in range(2)
    ]
    t0 = time.perf_counter()
    for t in ths:
        t.start()
    for t in ths:
        t.join()
    two = time.perf_counter() - t0
    return 2.0 * one / two


def _sweep_once(samples: int, loop: str, threads: int, jobs: int) -> tuple[float, list[Any]]:
    """Wall seconds of a sweep of ``samples`` samples of each shipped controller scenario,
    and the per-sample results (checks) to compare."""
    from dualarm.tools import sweep

    saved = {k: os.environ.get(k) for k in ("DUALARM_MUJOCO_LOOP", "DUALARM_THREADS")}
    os.environ["DUALARM_MUJOCO_LOOP"] = loop
    if loop == "python" and jobs == 1:
        os.environ["DUALARM_THREADS"] = "1"  # the Python loop as it ran: one run at a time
    try:
        t0 = time.perf_counter()
        results = []
        for i, name in enumerate(("paper_rac.json", "paper_impedance.json")):
            doc = sweep.run(MODELS / name, samples, seed=1 + i, jobs=jobs, threads=threads)
            results += [
                (r["index"], [(c["name"], c["value"]) for c in r["checks"]], r["failure"])
                for r in doc["results"]
            ]
        return time.perf_counter() - t0, results
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def sweep_figures(
    samples: int, repeats: int, progress: Callable[[str], object] = print
) -> dict[str, Any]:
    """``sweep_speedup`` and friends (module doc), medians over ``repeats`` interleaved."""
    walls: dict[str, list[float]] = {"native": [], "python": [], "python_jobs2": []}
    same = True
    for r in range(repeats):
        progress(f"[bench] sweep repeat {r + 1}/{repeats}: native (2 threads), Python loop")
        wn, rn = _sweep_once(samples, "native", threads=2, jobs=1)
        wp, rp = _sweep_once(samples, "python", threads=1, jobs=1)
        wj, rj = _sweep_once(samples, "python", threads=1, jobs=2)
        walls["native"].append(wn)
        walls["python"].append(wp)
        walls["python_jobs2"].append(wj)
        same = same and rn == rp == rj
    med = {k: statistics.median(v) for k, v in walls.items()}
    return {
        "sweep_samples": 2 * samples,
        "sweep_native_threads2_wall_s": med["native"],
        "sweep_python_wall_s": med["python"],
        "sweep_python_jobs2_wall_s": med["python_jobs2"],
        "sweep_speedup": med["python"] / med["native"],
        "sweep_speedup_vs_processes": med["python_jobs2"] / med["native"],
        "sweep_same_results": bool(same),
    }


def suite_run() -> tuple[float, float]:
    """Wall seconds and peak RSS (MB) of ``dualarm validate --suite paper`` in a child."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "dualarm.cli",
                "validate",
                "--suite",
                "paper",
                "--out",
                str(Path(tmp) / "paper"),
                "--quiet",
            ],
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"validate failed ({proc.returncode}): {proc.stderr[-500:]}")
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return wall, peak_kb / 1024.0


def scene_figures(
    path: str | PathLike[str],
    repeats: int,
    duration: float = 0.5,
    progress: Callable[[str], object] = print,
) -> dict[str, Any]:
    """The 3-D figures of a scenario cut to ``duration`` s: per physics step (thread CPU
    time, medians of ``repeats`` interleaved runs) MuJoCo's bare C step loop of the scene's
    model (``mj_step`` alone, torques zero), the coupled native loop (the Rust controller
    driving that model: :func:`dualarm._core.mujoco_spatial_run`), the Rust plant's bare step
    and the Rust closed loop (the controller on the Rust plant)."""
    import json as _json

    from dualarm.spatial import scene3d, scene_control

    text, scene_file = scene_control.load_scenario(path)
    doc = _json.loads(text)
    doc["duration"] = duration
    text = _json.dumps(doc)
    scene = scene3d.load_scene(scene_file)
    sides = scene_control.Sides.same(scene)
    dt = scene_control.DT
    ctl0 = scene_control.controller(sides, text, str(path))
    sub = scene_control.substeps(ctl0.dt, dt)
    steps = ctl0.periods * sub
    keys = ("c_bare", "coupled", "rust_plant", "rust_loop")
    samples: dict[str, list[float]] = {k: [] for k in keys}
    zero = [[0.0] * len(q) for q in scene.q]
    for r in range(repeats):
        progress(f"[bench] scene repeat {r + 1}/{repeats}: MuJoCo bare (C), coupled, Rust")
        ms = scene_control.MujocoScene(scene, dt)
        t0 = time.thread_time()
        _core.mujoco_bare_steps(ms.m, ms.d, steps, True)
        samples["c_bare"].append((time.thread_time() - t0) / steps)
        ms = scene_control.MujocoScene(scene, dt)
        ctl = scene_control.controller(sides, text, str(path))
        t0 = time.thread_time()
        tr = _core.mujoco_spatial_run(ctl, ms.m, ms.d, ms.native_layout(sub), True)
        samples["coupled"].append((time.thread_time() - t0) / steps)
        _whole(tr, "MuJoCo")
        plant = scene3d.rust_plant(scene)
        t0 = time.thread_time()
        plant.step(zero, dt, steps)
        samples["rust_plant"].append((time.thread_time() - t0) / steps)
        plant = scene3d.rust_plant(scene)
        ctl = scene_control.controller(sides, text, str(path))
        t0 = time.thread_time()
        tr = ctl.run(plant, sub)
        samples["rust_loop"].append((time.thread_time() - t0) / steps)
        _whole(tr, "Rust")
    med = {k: statistics.median(v) * 1e6 for k, v in samples.items()}
    return {
        "scene_scenario": str(path),
        "scene_steps_per_run": steps,
        "scene_c_bare_step_us": med["c_bare"],
        "scene_coupled_step_us": med["coupled"],
        "scene_rust_plant_step_us": med["rust_plant"],
        "scene_rust_loop_step_us": med["rust_loop"],
        "scene_coupled_over_c_bare": med["coupled"] / med["c_bare"],
        "scene_rust_plant_over_c_bare": med["rust_plant"] / med["c_bare"],
        "scene_rust_loop_over_coupled": med["rust_loop"] / med["coupled"],
    }


def compiled_figures(
    lib: str | PathLike[str], repeats: int, progress: Callable[[str], object] = print
) -> dict[str, Any]:
    """The compiled controller's figures of the module doc, on paper_rac (pads)."""
    from dualarm.controllers import Library
    from dualarm.isolation import IsolatedController

    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    steps = s.steps
    library = Library(lib)
    tr = run_mujoco(s, "pads", loop="native")
    _whole(tr, "the built-in controller")
    calls = 2000
    rows = [(float(t), x, v, f) for t, x, v, f in zip(
        tr["t"][:calls], np.hstack([tr["q"], tr["phi"]])[:calls],
        np.hstack([tr["qd"], tr["phi_dot"]])[:calls], tr["F"][:calls], strict=True)]  # fmt: skip
    keys = ("builtin", "in_process", "host", "python")
    samples: dict[str, list[float]] = {k: [] for k in keys}
    host = IsolatedController(str(lib), s)
    if host.error:
        raise RuntimeError(host.error)
    here = library(s)
    try:
        for r in range(repeats):
            progress(f"[bench] repeat {r + 1}/{repeats}: compiled controller {lib}")
            samples["builtin"].append(run_mujoco(s, "pads", loop="native")["loop_s"] / steps)
            t = run_mujoco(s, "pads", loop="native", controller=library)
            _whole(t, "the compiled controller")
            samples["in_process"].append(t["loop_s"] / steps)
            for name, c in (("host", host), ("python", here)):
                c.reset()
                w0 = time.perf_counter()
                for row in rows:
                    c.step(*row)
                samples[name].append((time.perf_counter() - w0) / len(rows))
    finally:
        host.close()
    med = {k: statistics.median(v) for k, v in samples.items()}
    return {
        "compiled_library": str(lib),
        "compiled_builtin_coupled_step_us": med["builtin"] * 1e6,
        "compiled_in_process_coupled_step_us": med["in_process"] * 1e6,
        "compiled_in_process_over_builtin": med["in_process"] / med["builtin"],
        "compiled_host_call_us": med["host"] * 1e6,
        "compiled_python_call_us": med["python"] * 1e6,
    }


def run(
    repeats: int = 5,
    with_suite: bool = True,
    progress: Callable[[str], object] = print,
    sweep: int = 0,
    arm: tuple[Any, ...] | None = None,
    arm_only: bool = False,
    arm_states: int = 200,
    scene: str | PathLike[str] | None = None,
    scene_only: bool = False,
    compiled: str | PathLike[str] | None = None,
    compiled_only: bool = False,
) -> dict[str, Any]:
    """Measure every figure; returns the JSON-ready dict (figures, ratios, targets, versions).
    ``sweep`` > 0 adds the sweep figures with that many samples per controller; ``arm`` =
    ``(file, hand)`` the arm figures (``arm_only``: those alone)."""
    arm_out = arm_figures(arm[0], arm[1], repeats, arm_states, progress=progress) if arm else {}
    if scene is not None:
        arm_out.update(scene_figures(scene, repeats, progress=progress))
    if compiled is not None:
        arm_out.update(compiled_figures(compiled, repeats, progress=progress))
    if arm_only or scene_only or compiled_only:
        return _finish(arm_out, repeats, 0)
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    steps = s.steps
    timer = _core.profiling_timer_active()
    keys = ("mujoco", "c_bare", "c_bare_timer", "coupled", "coupled_python", "threads2")
    samples: dict[str, list[float]] = {k: [] for k in keys}
    for r in range(repeats):
        progress(f"[bench] repeat {r + 1}/{repeats}: MuJoCo bare (Python, C), coupled, threads")
        samples["mujoco"].append(bare_mujoco_step_s(s, steps))
        samples["c_bare"].append(c_bare_step_s(s, steps, clear_timer=True))
        samples["c_bare_timer"].append(c_bare_step_s(s, steps, clear_timer=False))
        samples["coupled"].append(run_mujoco(s, "pads", loop="native")["loop_s"] / steps)
        samples["coupled_python"].append(run_mujoco(s, "pads", loop="python")["loop_s"] / steps)
        samples["threads2"].append(threads2_speedup(s))
    progress("[bench] Rust plant and controller")
    split = dualarm._core.time_rust_split(s, repeats)
    med = {k: statistics.median(v) for k, v in samples.items()}
    out = {
        "mujoco_step_us": med["mujoco"] * 1e6,
        "c_bare_step_us": med["c_bare"] * 1e6,
        "c_bare_timer_step_us": med["c_bare_timer"] * 1e6,
        "coupled_step_us": med["coupled"] * 1e6,
        "coupled_python_step_us": med["coupled_python"] * 1e6,
        "threads2_speedup": med["threads2"],
        "profiling_timer_active": bool(timer),
        "rust_plant_step_us": split["plant_step_s"] * 1e6,
        "rust_loop_step_us": split["loop_step_s"] * 1e6,
        "controller_step_us": split["controller_step_s"] * 1e6,
    }
    if sweep > 0:
        out.update(sweep_figures(sweep, max(1, min(repeats, 3)), progress))
    if with_suite:
        progress("[bench] dualarm validate --suite paper")
        walls = []
        peak = 0.0
        for _ in range(max(1, min(repeats, 3))):
            w, p = suite_run()
            walls.append(w)
            peak = max(peak, p)
        out["suite_wall_s"] = statistics.median(walls)
        out["suite_peak_mb"] = peak
    out["coupled_over_mujoco"] = out["coupled_step_us"] / out["mujoco_step_us"]
    out["coupled_over_c_bare"] = out["coupled_step_us"] / out["c_bare_step_us"]
    out["coupled_python_over_c_bare"] = out["coupled_python_step_us"] / out["c_bare_step_us"]
    out["mujoco_over_c_bare"] = out["mujoco_step_us"] / out["c_bare_step_us"]
    out["timer_cost_us"] = out["c_bare_timer_step_us"] - out["c_bare_step_us"]
    out["mujoco_over_rust_plant"] = out["mujoco_step_us"] / out["rust_plant_step_us"]
    out.update(arm_out)
    return _finish(out, repeats, steps)


def _finish(out: dict[str, Any], repeats: int, steps: int) -> dict[str, Any]:
    """The targets met or missed, the run's settings, versions, machine and the bounds."""
    out["targets"] = {}
    for key, (op, target) in TARGETS.items():
        if key in out:
            v = out[key]
            met = {"<=": v <= target, "<": v < target, ">=": v >= target}[op]
            out["targets"][key] = {"value": v, "target": f"{op} {target}", "met": bool(met)}
    out["repeats"] = repeats
    if steps:
        out["steps_per_run"] = steps
    out["versions"] = {
        "dualarm": dualarm.__version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }
    from dualarm.parallel import available_cpus

    out["machine"] = {
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "cpus_available": available_cpus(),
        "processor": platform.processor() or platform.machine(),
    }
    out["bounds"] = {
        "coupled_over_c_bare": "each period the native loop evaluates the sensors at the new "
        "state with the held torque (the acceleration stage once more than mj_step: the "
        "lagged-sensor semantics), reads the state, pad sensors, slides and connect rows, and "
        "steps and records the Rust controller",
        "threads2_speedup": "two threads need two free cores; on a shared machine another "
        "process takes its share (cpus_available)",
        "sweep_speedup": "a sweep sample is mostly RK4 physics steps (the converged "
        "reference and the floor's reruns: 40 MuJoCo steps per control period); the native "
        "loop removes the Python overhead and the profiling timer around them (about 1.25x) "
        "and two threads add at most the second core",
        "scene_coupled_over_c_bare": "each control period (10 physics steps) the native loop "
        "evaluates the sensors at the new state (mj_forward), reads the pad joints' passive "
        "forces, and steps and records the Rust controller (the 3-D decomposition, the "
        "manipulability gradient and its central difference along q_dot)",
        "arm_rust_over_mujoco": "MuJoCo's pipeline also places every geom and site of the "
        "file in mj_kinematics; the core's cost grows with the chain's links only",
        "suite_wall_s": "the suite's work (the reference and floor reruns of both "
        "controllers on both variants, the L1 sampling, the figures and animations) is about "
        "15 s of CPU; two cores bound its wall time from below at about half of that",
    }
    return out


def print_summary(res: dict[str, Any], out: TextIO | None = None) -> None:
    """Human-readable figures with their targets."""
    out = out or sys.stdout
    for key in (
        "mujoco_step_us",
        "c_bare_step_us",
        "c_bare_timer_step_us",
        "coupled_step_us",
        "coupled_python_step_us",
        "threads2_speedup",
        "rust_plant_step_us",
        "rust_loop_step_us",
        "controller_step_us",
        "sweep_native_threads2_wall_s",
        "sweep_python_wall_s",
        "sweep_python_jobs2_wall_s",
        "sweep_speedup",
        "sweep_speedup_vs_processes",
        "suite_wall_s",
        "suite_peak_mb",
        "arm_rust_terms_us",
        "arm_mujoco_terms_us",
        "arm_pinocchio_terms_us",
        "scene_c_bare_step_us",
        "scene_coupled_step_us",
        "scene_rust_plant_step_us",
        "scene_rust_loop_step_us",
        "compiled_builtin_coupled_step_us",
        "compiled_in_process_coupled_step_us",
        "compiled_in_process_over_builtin",
        "compiled_host_call_us",
        "compiled_python_call_us",
    ):
        if key in res:
            print(f"{key:<30} {res[key]:10.3f}", file=out)
    for key in ("coupled_over_c_bare", "coupled_python_over_c_bare", "mujoco_over_c_bare"):
        if key in res:
            print(f"{key:<30} {res[key]:10.3f}", file=out)
    if "arm_file" in res:
        print(
            f"arm: {res['arm_file']} (hand {res['arm_hand']}, {res['arm_joints']} joints, "
            f"{res['arm_bodies']} bodies, {res['arm_geoms']} geoms); Rust and MuJoCo terms "
            f"agree to {res['arm_terms_agree']:.1e}",
            file=out,
        )
    if "arm_pinocchio_not_measured" in res:
        print(f"pinocchio not measured: {res['arm_pinocchio_not_measured']}", file=out)
    if "sweep_same_results" in res:
        same = "identical" if res["sweep_same_results"] else "DIFFERENT"
        print(f"sweep per-sample results: {same} across loops, threads and processes", file=out)
    if "profiling_timer_active" in res:
        print(
            f"profiling timer (mjcb_time): {'active' if res['profiling_timer_active'] else 'off'}"
            f" in this process (cleared by the native loop for its runs; costs "
            f"{res['timer_cost_us']:.2f} us per mj_step here)",
            file=out,
        )
    for key, t in res["targets"].items():
        flag = "met" if t["met"] else "MISSED"
        print(f"target {key:<28} {t['value']:8.3f} {t['target']:<8} {flag}", file=out)
    for key, why in res["bounds"].items():
        if not res["targets"].get(key, {}).get("met", True):
            print(f"  {key} is bounded by: {why}", file=out)


def write_json(res: dict[str, Any], path: Path) -> None:
    """Write the results atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from dualarm.outputs.staging import write_file_atomic

    write_file_atomic(path, lambda p: p.write_text(json.dumps(res, indent=2)))
