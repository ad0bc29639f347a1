"""Three arms on one object through the bindings (the core's n-arm plant and controllers,
``rust_core/tests`` for the physics): robosuite's Panda three times at 120 degrees around a
box, a rigid grasp; the plant's internal components are the virtual linkage's twelve, and the
built-in RAC stepped from Python squeezes every member to its setpoint and lifts the box.
The shipped three-Panda scenes pass L1 and L2 and a third arm's planted error fails L2; a
three-arm scenario passes the closed loop on MuJoCo (L3, L4) and a third pad's planted error
fails L3."""

import json
import math

import numpy as np
import pytest

from dualarm._core import Controller, SpatialGrasp, SpatialPlant
from dualarm.spatial import scene3d
from dualarm.spatial.arms import load_arm

from .conftest import MODELS

PANDA = "pkg:robosuite/models/assets/robots/panda/robot.xml"
Q = [0.0, 0.6, 0.0, -1.8, 0.0, 2.4, 0.8]


def _plant():
    f = scene3d.resolve(PANDA, MODELS / "scenes")
    arms, hands = [], []
    for k in range(3):
        phi = -math.pi / 2 + 2 * math.pi * k / 3
        yaw = phi + math.pi
        a = load_arm(f, "right_hand", base_pos=[0.55 * math.cos(phi), 0.55 * math.sin(phi), 0.0],
                     base_quat=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])  # fmt: skip
        arms.append(a)
        hands.append(a.hand(np.array(Q)))
    centre = np.mean([p for p, _ in hands], axis=0)
    return SpatialPlant(
        arms=[a._core for a in arms], mass=1.2, inertia=(np.eye(3) * 5e-3).tolist(),
        grasp=SpatialGrasp("rigid"), pad_pos=[list(p - centre) for p, _ in hands],
        pad_rot=[np.asarray(r).tolist() for _, r in hands], pad_mass=[0.05] * 3,
        pad_inertia=[(np.eye(3) * 2e-5).tolist()] * 3, compliance=[[5e3, 20.0, 40.0, 0.2]] * 3,
        gravity=[0.0, 0.0, -9.81], q=[Q] * 3, qd=[[0.0] * 7] * 3, pos=list(centre),
        quat=[1.0, 0.0, 0.0, 0.0], twist=[0.0] * 6,
    )  # fmt: skip


@pytest.mark.unit
def test_three_hands_have_the_linkage_components():
    p = _plant()
    names = p.internal_names
    assert len(names) == 12 and names[:3] == [
        "compression 1-2",
        "compression 1-3",
        "compression 2-3",
    ]
    assert p.wrenches().shape == (18,) and len(p.state()["q"]) == 3
    arm = load_arm(scene3d.resolve(PANDA, MODELS), "right_hand")._core
    bad = {"arms": [arm] * 3, "mass": 1.0, "inertia": np.eye(3).tolist(),
           "grasp": SpatialGrasp("rigid"), "pad_pos": [[0.0] * 3] * 3,
           "pad_rot": [np.eye(3).tolist()] * 3, "pad_mass": [0.05] * 2,
           "pad_inertia": [np.eye(3).tolist()] * 3, "compliance": [[1.0] * 4] * 3,
           "gravity": [0.0, 0.0, -9.81], "q": [Q] * 3, "qd": [[0.0] * 7] * 3, "pos": [0.0] * 3,
           "quat": [1.0, 0.0, 0.0, 0.0], "twist": [0.0] * 6}  # fmt: skip
    with pytest.raises(ValueError, match="pad_mass: 2 entries for 3 arms"):
        SpatialPlant(**bad)  # the sizes are checked before anything is built


@pytest.mark.e2e
def test_three_arms_squeeze_and_lift_with_the_built_in_rac():
    p = _plant()
    setpoint = [10.0, 10.0, 10.0, 1.0, -1.0, 0.5, 0.05, 0.1, -0.1, -0.05, 0.08, 0.06]
    scen = {"duration": 3.0, "dt": 0.001,
            "trajectory": {"lift": [0.0, 0.0, 0.05], "turn": [0.0, 0.0, 0.1],
                           "start": 0.3, "end": 1.3},
            "internal": {"setpoint": setpoint, "ramp": 0.3},
            "controller": {"type": "rac", "kp": 100, "kd": 20, "ki": 0, "kfp": 0.5, "kfi": 5,
                           "kdi": 10, "kappa": 1, "knull": 10, "knull_i": 0}}  # fmt: skip
    ctl = Controller.spatial(p, json.dumps(scen), "three.json")
    for _ in range(3000):
        st = p.state()
        x = np.concatenate([*st["q"], st["pos"], st["quat"]])
        v = np.concatenate([*st["qd"], st["twist"]])
        tau, diag = ctl.step(st["t"], x, v, p.wrenches())
        tau = np.asarray(tau)
        p.step([tau[:7], tau[7:14], tau[14:]], 2.5e-4, 4)
    vi, vid = np.asarray(diag["V_I"]), np.asarray(diag["V_Id"])
    np.testing.assert_allclose(vi[:3], vid[:3], rtol=0.01)  # each member's compression
    np.testing.assert_array_less(np.abs(diag["e"][:3]), 1e-3)  # lifted 5 cm: within 1 mm
    assert len(diag["w"]) == 3


SCENES = MODELS / "scenes"


@pytest.mark.e2e
@pytest.mark.parametrize("grasp", ["rigid", "point"])
def test_three_pandas_scene_passes_l1_and_l2_and_names_a_third_arm_error(grasp, tmp_path):
    # the scene's models (each arm's L1, the grasp springs, the free chain at L2) agree; a
    # 1 % mass error in the third arm's MuJoCo link fails L2
    import subprocess
    import sys

    from dualarm.spatial import scene_check
    from dualarm.spatial.scene_suspects import plant

    f = SCENES / f"three_pandas_box_{grasp}.json"
    argv = ["validate", "--scene", str(f), "--out", str(tmp_path / "r"), "--quiet"]
    r = subprocess.run([sys.executable, "-m", "dualarm", *argv], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    names = json.dumps(report)
    assert "L1 arm 2" in names and "L1 grasp springs" in names
    sc = scene3d.load_scene(f)
    planted, edit = plant(sc, "arm2 link3 mass", 0.01)
    checks = scene_check.l2_checks(planted, 0.05, rust_scene=sc, edit=edit)
    assert any(c.severity == "fail" for c in checks), [(c.name, c.value / c.budget) for c in checks]


@pytest.mark.e2e
def test_a_three_arm_scenario_passes_every_level_and_l3_names_a_third_pad_error(tmp_path):
    # the closed loop on MuJoCo holds three arms: the rigid RAC scenario cut short passes
    # validate (L1-L4, the twelve internal components compared one by one), and 0.1 % more
    # stiffness in the third pad's MuJoCo springs fails L3 on the internal components
    import dataclasses
    import subprocess
    import sys

    from dualarm.spatial import scene_control

    doc = json.loads((SCENES / "three_pandas_box_rigid_rac.json").read_text())
    doc.update(duration=3.0, scene=str(SCENES / "three_pandas_box_rigid.json"))
    doc["trajectory"].update(start=0.2, end=1.2)
    doc["internal"]["ramp"] = 0.2
    f = tmp_path / "three_rac.json"
    f.write_text(json.dumps(doc))
    argv = ["validate", "--scenario", str(f), "--out", str(tmp_path / "r"), "--quiet"]
    r = subprocess.run([sys.executable, "-m", "dualarm", *argv], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    report = json.loads((tmp_path / "r" / "report.json").read_text())
    l3 = {c["name"] for c in report["checks"] if c["name"].startswith("L3 internal")}
    assert {"L3 internal compression 2-3", "L3 internal bending v 1-3"} <= l3 and len(l3) == 12
    text = json.dumps(doc | {"duration": 1.0})
    sc = scene3d.load_scene(SCENES / "three_pandas_box_rigid.json")
    comp = [list(c) for c in sc.compliance]
    comp[2][0] *= 1.001
    planted = scene_control.Sides(rust=sc, mujoco=dataclasses.replace(sc, compliance=comp))
    checks = scene_control.l3_checks(planted, text, "three.json", "three")
    failed = [c.name for c in checks if c.severity == "fail"]
    print("0.1 % third pad stiffness:", [(c.name, f"{c.value / c.budget:.2f}") for c in checks])
    assert any(n.startswith("L3 internal") for n in failed), failed


@pytest.mark.unit
def test_a_scene_of_the_wrong_sizes_is_refused(tmp_path, capsys):
    from .conftest import one_line_2

    bad = json.loads((SCENES / "three_pandas_box_point.json").read_text())
    bad["grasp"]["hands"] = bad["grasp"]["hands"][:2]
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(bad))
    one_line_2(["validate", "--scene", str(f)], capsys, "grasp.hands: 2 entries for 3 arms")
    bad = json.loads((SCENES / "three_pandas_box_point.json").read_text())
    bad["arms"] = bad["arms"] * 3
    f.write_text(json.dumps(bad))
    one_line_2(["validate", "--scene", str(f)], capsys, "arms: expected a list of 2 to 8")
