"""``dualarm bench``: the figures users wait on, measured in one run, as medians and ratios.

On the paper RAC scenario (pads variant, RK4, one physics step per 1 ms period, the same
model and flags for every MuJoCo figure):

- ``mujoco_step_us``: a bare MuJoCo loop from Python, ``ctrl`` set and ``mj_step`` only;
- ``c_bare_step_us``: the same steps in a C loop (MuJoCo's own ``rollout``, one thread,
  controls given): the floor of any loop that calls ``mj_step``;
- ``coupled_step_us``: the harness's own loop (:func:`dualarm.mujoco_plant.run_mujoco`, the
  real code path: Rust controller through PyO3, lagged sensor, recording), loop time only;
- ``rust_plant_step_us``: the Rust closed chain alone (RK4 period + contact forces), replaying
  the run's torques; ``rust_loop_step_us`` the full Rust loop of ``simulate``;
- ``controller_step_us``: one controller step for both arms (Rust, replaying measurements);
- ``suite_wall_s`` and ``suite_peak_mb``: ``dualarm validate --suite paper`` (both controllers,
  both variants, reports with plots) in a child process, wall time and peak RSS.

The loop figures are thread CPU time (``time.thread_time``: another process on the shared
machine does not count), each the median of ``--repeats`` (default 7) runs of the variants
interleaved in one process, with their ratios from the same run. ``profiling_timer_active``
is whether ``mujoco.get_mjcb_time()`` reports a timer callback (``mjcb_time``; a callback set
inside the library without the Python API would not show; the C loop runs in this same
process, so it pays whatever the Python loop pays). ``threads2_speedup`` is
null: the coupled loop runs in Python and holds the GIL, so two threads cannot run it in
parallel (a native loop that releases it is the open issue). Targets (ratios in one run):
coupled <= 1.10 x bare MuJoCo; Rust plant >= 5 x faster than the MuJoCo step; controller step
<= 1 us; suite <= 15 s and <= 500 MB.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

import dualarm
from dualarm import mjcf
from dualarm.mujoco_plant import run_mujoco
from dualarm.paths import MODELS

TARGETS = {
    "coupled_over_mujoco": ("<=", 1.10),
    "mujoco_over_rust_plant": (">=", 5.0),
    "controller_step_us": ("<=", 1.0),
    "suite_wall_s": ("<=", 15.0),
    "suite_peak_mb": ("<=", 500.0),
}


def _pads_model(scenario):
    m = mujoco.MjModel.from_xml_string(mjcf.build(scenario.model, "pads"))
    m.opt.timestep = scenario.dt
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    return m, d


def bare_mujoco_step_s(scenario, steps: int) -> float:
    """Thread CPU seconds per ``mj_step`` of the pads model from a Python loop (ctrl held)."""
    m, d = _pads_model(scenario)
    tau = np.zeros(m.nu)
    t0 = time.thread_time()
    for _ in range(steps):
        d.ctrl[:] = tau
        mujoco.mj_step(m, d)
    return (time.thread_time() - t0) / steps


def c_bare_step_s(scenario, steps: int) -> float:
    """Thread CPU seconds per ``mj_step`` of the same model in a C loop: MuJoCo's ``rollout``
    on one thread (the calling one), zero controls, state and sensors recorded."""
    from mujoco import rollout

    m, d = _pads_model(scenario)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    control = np.zeros((1, steps, m.nu))
    t0 = time.thread_time()
    rollout.rollout(m, d, state[None, :], control)
    return (time.thread_time() - t0) / steps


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


def run(repeats: int = 5, with_suite: bool = True, progress=print) -> dict:
    """Measure every figure; returns the JSON-ready dict (figures, ratios, targets, versions)."""
    s = dualarm.load_scenario(MODELS / "paper_rac.json")
    steps = s.steps
    samples: dict[str, list[float]] = {k: [] for k in ("mujoco", "c_bare", "coupled")}
    for r in range(repeats):
        progress(f"[bench] repeat {r + 1}/{repeats}: MuJoCo bare (Python, C) and coupled loops")
        samples["mujoco"].append(bare_mujoco_step_s(s, steps))
        samples["c_bare"].append(c_bare_step_s(s, steps))
        samples["coupled"].append(run_mujoco(s, "pads")["loop_s"] / steps)
    progress("[bench] Rust plant and controller")
    split = dualarm._core.time_rust_split(s, repeats)
    out = {
        "mujoco_step_us": statistics.median(samples["mujoco"]) * 1e6,
        "c_bare_step_us": statistics.median(samples["c_bare"]) * 1e6,
        "coupled_step_us": statistics.median(samples["coupled"]) * 1e6,
        "threads2_speedup": None,
        "profiling_timer_active": mujoco.get_mjcb_time() is not None,
        "rust_plant_step_us": split["plant_step_s"] * 1e6,
        "rust_loop_step_us": split["loop_step_s"] * 1e6,
        "controller_step_us": split["controller_step_s"] * 1e6,
    }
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
    out["mujoco_over_c_bare"] = out["mujoco_step_us"] / out["c_bare_step_us"]
    out["mujoco_over_rust_plant"] = out["mujoco_step_us"] / out["rust_plant_step_us"]
    out["targets"] = {}
    for key, (op, target) in TARGETS.items():
        if key in out:
            v = out[key]
            met = v <= target if op == "<=" else v >= target
            out["targets"][key] = {"value": v, "target": f"{op} {target}", "met": bool(met)}
    out["repeats"] = repeats
    out["steps_per_run"] = steps
    out["versions"] = {
        "dualarm": dualarm.__version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }
    out["machine"] = {
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
    }
    out["bounds"] = {
        "coupled_over_mujoco": "each period the harness calls mj_step and then mj_forward "
        "(the sensors at the new state with the held torque: a whole extra forward pass), "
        "reads the pad sensors, slides and connect rows and the state through numpy in "
        "Python, and calls the Rust controller through PyO3 with recording; a bare loop "
        "pays none of that",
    }
    return out


def print_summary(res: dict, out=None) -> None:
    """Human-readable figures with their targets."""
    out = out or sys.stdout
    for key in (
        "mujoco_step_us",
        "c_bare_step_us",
        "coupled_step_us",
        "rust_plant_step_us",
        "rust_loop_step_us",
        "controller_step_us",
        "suite_wall_s",
        "suite_peak_mb",
    ):
        if key in res:
            print(f"{key:<24} {res[key]:10.3f}", file=out)
    print(f"{'coupled_over_c_bare':<24} {res['coupled_over_c_bare']:10.3f}", file=out)
    print(f"{'mujoco_over_c_bare':<24} {res['mujoco_over_c_bare']:10.3f}", file=out)
    print(
        f"profiling timer (mjcb_time) {'active' if res['profiling_timer_active'] else 'off'};"
        " threads2_speedup: n/a (the coupled loop holds the GIL)",
        file=out,
    )
    for key, t in res["targets"].items():
        flag = "met" if t["met"] else "MISSED"
        print(f"target {key:<24} {t['value']:8.3f} {t['target']:<8} {flag}", file=out)
    for key, why in res["bounds"].items():
        if not res["targets"].get(key, {}).get("met", True):
            print(f"  {key} is bounded by: {why}", file=out)


def write_json(res: dict, path: Path) -> None:
    """Write the results atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from dualarm.staging import write_file_atomic

    write_file_atomic(path, lambda p: p.write_text(json.dumps(res, indent=2)))
