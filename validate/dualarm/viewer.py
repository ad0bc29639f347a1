"""``dualarm view``: the MuJoCo plant of a scenario in ``mujoco.viewer`` (passive viewer), driven
by the scenario's Rust controller or by yours, paced to real time (``speed`` x).

The loop is the harness's own (:func:`dualarm.mujoco_plant.run_mujoco`'s period: sensors,
controller, held torque over ``substeps`` physics steps); the viewer only shows it. Closing
the window ends the run.
"""

from __future__ import annotations

import time

import numpy as np

import dualarm
from dualarm.checks import load_tolerances
from dualarm.errors import SimulationError
from dualarm.mujoco_plant import MujocoPlant


def run(scenario, variant: str = "pads", controller=None, speed: float = 1.0) -> str | None:
    """Show one run; returns why it stopped early (None when it reached ``t_end`` or the
    window was closed)."""
    import mujoco.viewer

    if not speed > 0:
        raise ValueError(f"--speed = {speed}: must be positive")
    sub = int(load_tolerances()["reference"]["substeps"])
    plant = MujocoPlant(scenario, variant, substeps=sub)
    if controller is None:
        ctrl = dualarm.Controller(scenario)
    else:
        from dualarm.controllers import instance

        ctrl = dualarm.Controller(scenario, python=instance(controller, scenario))
    tau = np.zeros(plant.n)
    with mujoco.viewer.launch_passive(plant.m, plant.d) as view:
        start = time.perf_counter()
        for _ in range(scenario.steps):
            if not view.is_running():
                return None
            try:
                ctrl.step_into(plant.t, plant.x(), plant.v(), plant.forces(), tau)
                plant.step(tau)
            except (dualarm.DualArmError, SimulationError) as e:
                return f"t = {plant.t:.4f} s: {e}"
            view.sync()
            lag = plant.t / speed - (time.perf_counter() - start)
            if lag > 0:
                time.sleep(lag)
    return None
