"""``dualarm view``: the MuJoCo plant of a scenario in ``mujoco.viewer`` (passive viewer), driven
by the scenario's Rust controller or by yours, paced to real time (``speed`` x).

The loop is the harness's own (:func:`dualarm.reference.mujoco_plant.run_mujoco`'s period: sensors,
controller, held torque over ``substeps`` physics steps, the same divergence test); the viewer
only shows it. Closing the window ends the run.
"""

from __future__ import annotations

from collections.abc import Callable
from os import PathLike
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import mujoco

    from dualarm._core import Scenario


import time

import numpy as np

from dualarm.reference.mujoco_plant import MujocoPlant
from dualarm.reference.settings import RunSettings


def run(
    scenario: Scenario,
    variant: str = "pads",
    controller: Any = None,
    speed: float = 1.0,
    hold: bool = True,
) -> str | None:
    """Show one run; returns why it stopped early (None when it reached ``t_end`` or the
    window was closed). With ``hold`` the window stays open on the last state until you close
    it."""

    if not speed > 0:
        raise ValueError(f"--speed = {speed}: must be positive")
    sub = RunSettings.load().substeps
    plant = MujocoPlant(scenario, variant, substeps=sub)
    from dualarm.controllers import core_controller

    ctrl = core_controller(scenario, controller)
    tau = np.zeros(plant.n)

    def advance(k: int) -> tuple[float, str | None]:
        _, failure = plant.period(ctrl, k, tau)  # the period of run_mujoco
        return plant.t, failure

    return _play(plant.m, plant.d, scenario.steps, advance, speed, hold)


def _play(
    m: mujoco.MjModel,
    d: mujoco.MjData,
    periods: int,
    advance: Callable[[int], tuple[float, str | None]],
    speed: float,
    hold: bool,
) -> str | None:
    """Show ``periods`` control periods of ``m``/``d`` in MuJoCo's passive viewer in real time
    divided by ``speed``: ``advance(k)`` runs period ``k`` and returns the simulated time after
    it and why the run stopped (or None); with ``hold`` the window stays open until it is
    closed. Returns why the run stopped early, or None."""
    import threading

    import mujoco.viewer

    before = set(threading.enumerate())
    view = mujoco.viewer.launch_passive(m, d)
    threads = [t for t in threading.enumerate() if t not in before]  # the viewer's own
    failure = None
    try:
        start = time.perf_counter()
        for k in range(periods):
            if not view.is_running():
                break
            t, failure = advance(k)
            if failure:
                break
            view.sync()
            lag = t / speed - (time.perf_counter() - start)
            if lag > 0:
                time.sleep(lag)
        while hold and view.is_running():
            time.sleep(0.05)
    finally:
        # close and wait for the render thread to end: a process that exits while it still
        # renders dies in GLX (MuJoCo's exit handler terminates GLFW under it: a segfault,
        # seen under Xvfb on a loaded machine in about 1 of 4 runs with a fixed 0.2 s wait)
        view.close()
        for th in threads:
            th.join(timeout=30)
    return failure


def run_scene(
    path: str | PathLike[str],
    speed: float = 1.0,
    hold: bool = True,
    user: str | None = None,
    in_process: bool = False,
) -> str | None:
    """Show a 3-D scenario (``path``; its scene) on the scene's MuJoCo model driven by the Rust
    controller (``user``: your own, ``module:Class``, in a process of its own), in real time:
    the loop of :func:`dualarm.spatial.scene_control.mujoco_trace`, one control period per frame.
    Returns why it stopped early, or None."""
    from dualarm.isolation import load_optional
    from dualarm.spatial import scene3d, scene_control

    if not speed > 0:
        raise ValueError(f"--speed = {speed}: must be positive")
    text, scene_file = scene_control.load_scenario(path)
    scene = scene3d.load_scene(scene_file)
    sides = scene_control.Sides.same(scene)
    setup = scene_control.setup(sides, text, str(path))
    mine = load_optional(user, setup, in_process) if user else None
    ctl = scene_control.controller(sides, text, str(path), mine)
    ms = scene_control.MujocoScene(scene, scene_control.DT)
    n = scene_control.substeps(ctl.dt, scene_control.DT)

    def advance(_k: int) -> tuple[float, str | None]:
        _, failure = scene_control.period(ms, ctl, n)  # the period of mujoco_trace
        return ms.d.time, failure

    return _play(ms.m, ms.d, ctl.periods, advance, speed, hold)
