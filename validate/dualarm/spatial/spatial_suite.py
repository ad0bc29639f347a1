"""``dualarm validate --suite spatial`` and ``dualarm validate --scene FILE --scenario FILE``:
two real arms holding one object in 3-D, every level.

Per scene: L1 and L2 as ``check-scene`` runs them (:mod:`dualarm.spatial.scene_check`); per
scenario on
it: L3 and L4 (:mod:`dualarm.spatial.scene_control`). The report folder (``--out``, default
``reports/spatial``) is the one report of every suite (``dualarm.report/3``,
:mod:`dualarm.suite`): its ``spatial.scenarios`` and, per scenario, panels of every internal
component against its setpoint and of the pose error on both plants, the 3-D frames, and each
run's trace (``<scenario>_<plant>.npz``, the fields of
:func:`dualarm._core.spatial_trace_fields`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dualarm.spatial.scene3d import Scene3

import argparse
import sys
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from dualarm.paths import MODELS

#: The spatial suite: scenes (under ``models/scenes``) and the scenarios run on each.
SPATIAL = {
    "two_pandas_box_rigid.json": [
        "two_pandas_box_rigid_rac.json",
        "two_pandas_box_rigid_impedance.json",
    ],
    "two_pandas_box_point.json": [
        "two_pandas_box_point_rac.json",
        "two_pandas_box_point_impedance.json",
    ],
    "two_viperx_box_rigid.json": [
        "two_viperx_box_rigid_rac.json",
        "two_viperx_box_rigid_impedance.json",
    ],
}
#: The arms suite (``--suite arms``): the scenes of more than two arms and of two arms from one
#: robot file, each with RAC and impedance (a suite of its own, not in ``--suite all``: 131 s
#: on this project's 2-core machine).
ARMS = {
    "baxter_box_rigid.json": ["baxter_box_rigid_rac.json", "baxter_box_rigid_impedance.json"],
    "three_pandas_box_rigid.json": [
        "three_pandas_box_rigid_rac.json",
        "three_pandas_box_rigid_impedance.json",
    ],
    "three_pandas_box_point.json": [
        "three_pandas_box_point_rac.json",
        "three_pandas_box_point_impedance.json",
    ],
}
#: The 3-D suites by name.
SUITES3 = {"spatial": SPATIAL, "arms": ARMS}


def scenario_checks(
    scene: Scene3, text: str, file: str, label: str, user: Any = None
) -> tuple[list[Any], dict[str, Any]]:
    """L3 and L4 of one scenario (and the contact variant's realism checks), and its nominal
    traces. ``user``: your own controller (:func:`dualarm.spatial.scene_control.controller`) instead
    of the scenario's; a run it ends (an exception, torques of the wrong size or not finite)
    is one failed check naming why, and no traces."""
    from dualarm.errors import DualArmError
    from dualarm.gate.checks import Check
    from dualarm.spatial import scene_control

    sc = scene_control
    sides = sc.Sides.same(scene)
    traces: dict[str, Any] = {}
    # every run of the scenario in one pool (no core idle between the levels' batches), the
    # slowest first: MuJoCo at half its step
    levels = {
        "l3": sc.l3_jobs(sides, text, file, user),
        "l4": sc.l4_jobs(sides, text, file, user),
        "contact": sc.contact_jobs(sides, text, file, user),
    }
    jobs = {(lv, k): fn for lv, js in levels.items() for k, fn in js.items()}
    slow = [key for key in jobs if key[1] in ("mujoco_half", "mujoco_weld")]
    jobs = {key: jobs[key] for key in slow + [k for k in jobs if k not in slow]}
    try:
        done = sc.run_jobs(jobs)
    except DualArmError as e:
        if user is None:
            raise
        why = " ".join(str(e).split())
        return [Check("L3 run completed", "L3", 1.0, 0.0, "1", label, why)], {}
    runs = {lv: {k: done[(lv, k)] for k in js} for lv, js in levels.items()}
    checks = sc.l3_checks(sides, text, file, label, traces, user, runs["l3"])
    checks += sc.l4_checks(sides, text, file, label, traces, user, runs["l4"])
    checks += sc.contact_checks(sides, text, file, label, traces, user, runs["contact"] or None)
    return checks, traces


def figure(name: str, traces: dict[str, Any], names: list[Any], path: Path) -> None:
    """Every internal component against its setpoint, and the pose error, on both plants
    (and on the contact variant's runs, when there are any)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nb = len(names)
    fig, axes = plt.subplots(nb + 1, 1, figsize=(8, 1.8 * (nb + 1)), sharex=True)
    axes = np.atleast_1d(axes)
    styles = (("rust", "-"), ("mujoco", "--"), ("rust-squeezed", "-."), ("mujoco-contact", ":"))
    for plant, ls in styles:
        if plant not in traces:
            continue
        tr = traces[plant]
        t = tr["t"][:, 0]
        for c in range(nb):
            axes[c].plot(t, tr["V_I"][:, c], ls, label=f"{plant}")
            if plant == "rust":
                axes[c].plot(t, tr["V_Id"][:, c], ":", color="k", label="setpoint")
        e = tr["e"]
        axes[nb].semilogy(
            t, np.linalg.norm(e[:, :3], axis=1) + 1e-12, ls, label=f"{plant} position (m)"
        )
        axes[nb].semilogy(
            t, np.linalg.norm(e[:, 3:], axis=1) + 1e-12, ls, label=f"{plant} angle (rad)"
        )
    unit = {True: "N m", False: "N"}
    for c, n in enumerate(names):
        axes[c].set_ylabel(f"{n}\n({unit[n.startswith(('torsion', 'bending'))]})", fontsize=8)
    axes[0].legend(fontsize=7, loc="lower right")
    axes[nb].legend(fontsize=7, loc="upper right")
    axes[nb].set_xlabel("t (s)")
    axes[0].set_title(name, fontsize=9)
    # a fixed layout: tight_layout measured every label's extent, 1.4 s of the suite's figures
    fig.subplots_adjust(left=0.12, right=0.98, bottom=0.35 / (nb + 1), top=1 - 0.3 / (nb + 1),
                        hspace=0.15)  # fmt: skip
    fig.savefig(path, dpi=80)
    plt.close(fig)


#: Frames of the 3-D motion in the report (times spread over the run), and their size (px).
FRAMES = 6
FRAME_SIZE = (320, 240)


def frames(scene: Scene3, traces: dict[str, Any], path: Path) -> str:
    """Both runs drawn by MuJoCo's offscreen renderer on the scene's MuJoCo model, at
    :data:`FRAMES` times: the MuJoCo run from its own trace, the Rust run by setting its joint
    angles and object pose on the same model (the pads on their hands), one row each, into the
    PNG ``path``. ``""`` when drawn, else why not (no OpenGL context here: the report says so
    and goes on)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mujoco

    from dualarm.spatial.scene_control import MujocoScene

    ms = MujocoScene(scene, 1e-4)
    m, d = ms.m, ms.d
    w, h = FRAME_SIZE
    try:  # a headless EGL context (no display needed), MuJoCo's offscreen buffer
        from mujoco.egl import GLContext

        gl = GLContext(w, h)
        gl.make_current()
        # software rendering here (no GPU): no multisampling, shadows or reflections, which
        # cost most of a frame's time and show nothing the report needs
        m.vis.quality.offsamples = 0
        con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
    except Exception as e:  # no OpenGL here: not an error of the run
        return f"{type(e).__name__}: {e}"
    scn = mujoco.MjvScene(m, maxgeom=20000)
    scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
    scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
    scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
    opt, pert = mujoco.MjvOption(), mujoco.MjvPerturb()
    rect = mujoco.MjrRect(0, 0, w, h)
    rgb = np.zeros((h, w, 3), np.uint8)

    def render() -> np.ndarray:
        mujoco.mjv_updateScene(m, d, opt, pert, cam, int(mujoco.mjtCatBit.mjCAT_ALL), scn)
        mujoco.mjr_render(rect, scn, con)
        mujoco.mjr_readPixels(rgb, None, rect, con)
        return np.flipud(rgb).copy()

    cam = mujoco.MjvCamera()
    # look across the line through the hands (both arms side by side in the frame), from
    # far enough that the sphere around every geom of the scene at its start fits the view
    from dualarm.spatial.arms import quat_matrix

    mujoco.mj_forward(m, d)
    centre, radius = _extent(m, d)
    cam.lookat[:] = centre
    d_h = quat_matrix(scene.quat) @ (np.asarray(scene.pad_pos[1]) - scene.pad_pos[0])
    azimuth = float(np.degrees(np.arctan2(d_h[1], d_h[0]))) + 90.0
    half = np.radians(float(m.vis.global_.fovy)) / 2
    cam.distance, cam.azimuth, cam.elevation = radius / np.sin(half), azimuth, -25.0
    n = len(traces["rust"]["t"])
    rows = list(traces)
    fig, axes = plt.subplots(len(rows), FRAMES, figsize=(2.2 * FRAMES, 1.8 * len(rows)))
    axes = np.atleast_2d(axes)
    f = ms.free
    try:
        for r, plant in enumerate(rows):
            tr = traces[plant]
            for c, k in enumerate(np.linspace(0, n - 1, FRAMES).astype(int)):
                d.qpos[:] = m.qpos0
                d.qpos[ms.qpos] = tr["q"][k]
                d.qpos[f : f + 3], d.qpos[f + 3 : f + 7] = tr["pos"][k], tr["quat"][k]
                mujoco.mj_forward(m, d)
                axes[r, c].imshow(render())
                axes[r, c].set_xticks([])
                axes[r, c].set_yticks([])
                if r == 0:
                    axes[r, c].set_title(f"t = {tr['t'][k, 0]:.2f} s", fontsize=8)
            axes[r, 0].set_ylabel(plant, fontsize=9)
        # a fixed layout (tight_layout measured every image's extent)
        fig.subplots_adjust(left=0.04, right=0.995, bottom=0.01, top=0.92, wspace=0.03,
                            hspace=0.12)  # fmt: skip
        fig.savefig(path, dpi=80)
    finally:
        plt.close(fig)
        con.free()
        gl.free()
    return ""


def _extent(m: Any, d: Any) -> tuple[np.ndarray, float]:
    """The centre (world, m) of the box around every geom's bounding sphere in the state
    ``d`` (planes, of no bound, left out), and the radius of the sphere about it holding
    them all."""
    keep = m.geom_rbound > 0
    pos, r = d.geom_xpos[keep], m.geom_rbound[keep]
    if not len(r):
        return np.zeros(3), 1.0
    centre = ((pos - r[:, None]).min(axis=0) + (pos + r[:, None]).max(axis=0)) / 2
    return centre, float((np.linalg.norm(pos - centre, axis=1) + r).max())


def spatial_drawings(
    report_dir: Path, scenarios: list[dict[str, Any]]
) -> list[tuple[Path, Callable[[Path], Any]]]:
    """What ``dualarm report`` draws again for a report's 3-D scenarios (:data:`SPATIAL_RUN`
    entries): ``(png path, writer)`` pairs, every name checked to be a plain file inside
    ``report_dir`` and every trace loaded before anything is written. The frames need the
    scene file an entry names: where it cannot be read (a report from another machine) the
    PNG there is kept and the reason printed."""
    from dualarm.errors import DualArmError, InputError
    from dualarm.outputs import trace
    from dualarm.outputs.report import inside
    from dualarm.spatial import scene3d, scene_check

    where = report_dir / "report.json"
    drawings: list[tuple[Path, Callable[[Path], Any]]] = []
    for s in scenarios:
        label = s["name"]
        traces = {}
        for name in s["traces"]:
            plant = name[len(label) + 1 : -len(".npz")] if name.startswith(f"{label}_") else ""
            if not plant or "." in plant:
                raise InputError(
                    where, f"scenarios[].traces entry {name!r}: not {label}_<plant>.npz"
                )
            traces[plant] = dict(trace.load(inside(report_dir, name, "trace", ".npz")))
        if s["figure"]:
            fig = inside(report_dir, s["figure"], "scenarios[].figure", ".png")
            drawings.append((fig, partial(figure, label, traces, s["internal"])))
        if s["frames"]:
            png = inside(report_dir, s["frames"], "scenarios[].frames", ".png")
            try:
                scene = scene3d.load_scene(scene_check.scene_path(s["scene"]))
            except DualArmError as e:
                print(f"{label}: 3-D frames kept as they were: {e}", file=sys.stderr)
                continue
            drawings.append((png, partial(frames, scene, traces)))
    return drawings


def shipped_runs(suite: str = "spatial") -> dict[str, list[tuple[Path, str]]]:
    """A 3-D suite of :data:`SUITES3` (by default :data:`SPATIAL`): scene file -> its
    scenarios ``(file, text)``."""
    from dualarm.spatial import scene_control

    return {
        str(MODELS / "scenes" / sc): [
            (MODELS / "scenes" / f, scene_control.load_scenario(MODELS / "scenes" / f)[0])
            for f in scenario_files
        ]
        for sc, scenario_files in SUITES3[suite].items()
    }


def checked_sides(runs: dict[str, list[tuple[Path, str]]]) -> dict[str, Any]:
    """Every scene of ``runs`` read and every scenario's controller built on it, before any
    work (bad input is a named error, exit 2); each scene's
    :class:`dualarm.spatial.scene_control.Sides` (its arms read once)."""
    from dualarm.spatial import scene3d, scene_control

    sides = {}
    for scene_file, scenarios in runs.items():
        sides[scene_file] = scene_control.Sides.same(scene3d.load_scene(Path(scene_file)))
        for f, text in scenarios:
            scene_control.controller(sides[scene_file], text, str(f))
    return sides


#: Random states of each arm's L1 in the 3-D suite (``--scene`` alone: 1000, as check-scene).
SUITE_STATES = 200


def run(
    runs: dict[str, list[tuple[Path, str]]],
    user: Any,
    progress: Callable[[str], None],
    states: int = SUITE_STATES,
) -> tuple[list[Any], list[dict[str, Any]], dict[str, tuple[Any, ...]]]:
    """Every scene's L1 and L2 checks and every scenario's L3 and L4 on it (``runs``: scene
    file -> its scenarios ``(file, text)``; ``user``: your controller's factory or None).
    Returns the checks, one report entry per scenario (:data:`SPATIAL_RUN` of
    :mod:`dualarm.outputs.output_schemas`, its figure and frames still to draw) and, per
    scenario, what :func:`write_artifacts` draws from: ``(traces, internal names, scene)``."""
    from dualarm.paths import display_path
    from dualarm.spatial import scene_check, scene_control

    checks: list[Any] = []
    scen: list[dict[str, Any]] = []
    files: dict[str, tuple[Any, ...]] = {}
    for scene_file, scenarios in runs.items():
        progress(f"[L1 L2] {Path(scene_file).name}")
        c, scene = scene_check.run(Path(scene_file), states=states)
        checks += c
        for f, text in scenarios:
            progress(f"[L3 L4] {f.name}")
            label = f.stem
            c, traces = scenario_checks(scene, text, str(f), label, user)
            checks += c
            ctl = scene_control.controller(scene_control.Sides.same(scene), text, str(f))
            names = ctl.internal_names
            entry = {
                "name": label,
                "file": display_path(f),
                "scene": display_path(scene_file),
                "grasp": str(scene.grasp),
                "internal": names,
                "figure": f"{label}.png",
                "traces": [f"{label}_{p}.npz" for p in traces],
            }
            scen.append(entry)
            files[label] = (traces, names, scene)
    return checks, scen, files


def write_artifacts(
    folder: Path, scen: list[dict[str, Any]], files: dict[str, tuple[Any, ...]]
) -> None:
    """Into ``folder`` (a report's staging folder): each scenario's traces (``.npz``), its
    figure and its 3-D frames; each entry of ``scen`` gets its ``frames`` and
    ``frames_missing`` (or no figure, when your controller ended the run)."""
    from dualarm.outputs.trace import save

    for entry in scen:
        label = entry["name"]
        traces, names, scene = files[label]
        for plant, tr in traces.items():
            save(folder / f"{label}_{plant}.npz", tr)
        if not traces:  # your controller ended the run: nothing to draw
            entry["figure"], entry["frames"] = None, None
            entry["frames_missing"] = "no run to draw"
            continue
        figure(label, traces, names, folder / f"{label}.png")
        entry["frames"] = f"{label}_frames.png"
        entry["frames_missing"] = frames(scene, traces, folder / entry["frames"])


def requested(
    args: argparse.Namespace,
) -> tuple[dict[str, list[tuple[Path, str]]], str, Any, int]:
    """What ``dualarm validate`` was asked to run in 3-D (``--suite spatial`` or ``arms``;
    ``--scene`` with ``--scenario`` files; ``--scene`` alone: the scene's L1 and L2 checks):
    ``(runs, suite name, your controller's factory or None, L1's random states)``, every scene
    and scenario read and every controller built first (bad input exits 2 before any work).
    Your controller is imported and constructed in a process of its own, never here
    (:func:`dualarm.isolation.load_optional`)."""
    from dualarm.isolation import load_optional
    from dualarm.spatial import scene_check, scene_control

    states = SUITE_STATES
    if args.scenario:
        runs: dict[str, list[tuple[Path, str]]] = {}
        from dualarm.paths import scenario_path

        for f in map(scenario_path, args.scenario):  # a file, or a shipped scenario's name
            given = scene_check.scene_path(args.scene) if args.scene else None
            text, named = scene_control.load_scenario(f, given)
            runs.setdefault(str(named), []).append((Path(f), text))
        name = "custom"
    elif args.scene:  # the scene alone: its L1 and L2, with check-scene's random states
        if getattr(args, "controller", None):
            from dualarm.errors import ValidationError

            raise ValidationError("--controller: give the --scenario it runs (--scene alone "
                                  "checks the scene: L1 and L2)")  # fmt: skip
        runs, name, states = {str(scene_check.scene_path(args.scene)): []}, "custom", 1000
    else:
        runs, name = shipped_runs(args.suite), args.suite
    sides = checked_sides(runs)
    spec = getattr(args, "controller", None)
    user = None
    if spec:  # the first scenario's setup (--scene alone has none: refused above)
        scene_file, scenarios = next(iter(runs.items()))
        f0, text0 = scenarios[0]
        setup = scene_control.setup(sides[scene_file], text0, str(f0))
        user = load_optional(spec, setup, getattr(args, "in_process", False))
    return runs, name, user, states
