"""Two real arms holding one object in 3-D on both plants (``dualarm.scene3d``): the Rust
reference plant against the MuJoCo model of the same scene built from robosuite's Panda files
(attached at two base poses by ``mujoco.MjSpec``), both free under gravity with zero torque for
50 ms (the arms sag 0.04 rad holding a 1.2 kg box).

The two plants differ by the weld's softness alone: halving the weld's time constant divides
the difference by four (measured 3.87 rigid, 3.97 point), and at MuJoCo's stiff setting it is
1.0e-8 rad (rigid) and 4.5e-11 rad (point). A planted 0.1 % error on the Rust side in the
object's mass shows as 15x (rigid) and 3000x (point) that floor, in the grasp's stiffness as
6.6x and 1500x."""

import dataclasses

import mujoco
import numpy as np
import pytest

from dualarm import scene3d
from tests.test_arms import _robosuite

S2 = np.sqrt(0.5)
Q0 = [
    np.array([0.3, 0.6, 0.0, -1.8, 0.0, 2.4, 0.8]),
    np.array([-0.3, 0.6, 0.0, -1.8, 0.0, 2.4, 0.8]),
]
ATT = np.array([0.98, 0.1, -0.1, 0.13]) / np.linalg.norm([0.98, 0.1, -0.1, 0.13])


def _scene(grasp):
    comp = (5e3, 20.0, 40.0, 0.2) if grasp == "rigid" else (5e3, 20.0, 0.0, 0.0)
    f = _robosuite("panda")
    return scene3d.grasp_at([f, f], ["right_hand"] * 2, [(0, -0.5, 0), (0, 0.5, 0)],
                            [(S2, 0, 0, S2), (S2, 0, 0, -S2)], Q0, 1.2,
                            np.diag([4e-3, 6e-3, 5e-3]), grasp, [comp] * 2, att=ATT)  # fmt: skip


def _difference(scene, rust_scene, solref=scene3d.WELD_SOLREF, dt=1e-4, steps=500):
    """Largest joint-angle difference (rad) between the plants over the run."""
    m, d, names = scene3d.mujoco_model(scene, dt, solref)
    p = scene3d.rust_plant(rust_scene)
    zero = [0.0] * 7
    worst = 0.0
    for _ in range(steps // 50):
        p.step(zero, zero, dt, 50)
        for _ in range(50):
            mujoco.mj_step(m, d)
        st = p.state()
        for i in range(2):
            worst = max(worst, float(np.abs(st[f"q{i}"] - d.qpos[names["qpos"][i]]).max()))
    return worst


@pytest.mark.parametrize("grasp", ["rigid", "point"])
def test_the_rust_plant_is_mujoco_up_to_the_weld(grasp):
    sc = _scene(grasp)
    m, d, _ = scene3d.mujoco_model(sc, 1e-4)
    assert np.abs(d.efc_pos).max() < 1e-12  # the welds hold the pads where the scene put them
    floor = _difference(sc, sc)
    softer = _difference(sc, sc, solref=(2 * scene3d.WELD_SOLREF[0], 1.0))
    assert 3.0 < softer / floor < 5.0, (floor, softer)  # the weld's, not the model's
    assert floor < (1e-7 if grasp == "rigid" else 1e-9), floor
    heavier = _difference(sc, dataclasses.replace(sc, mass=sc.mass * 1.001))
    c = list(sc.compliance[0])
    c[0] *= 1.001
    stiffer = _difference(sc, dataclasses.replace(sc, compliance=(tuple(c), tuple(c))))
    assert heavier > 10 * floor and stiffer > 5 * floor, (floor, heavier, stiffer)
