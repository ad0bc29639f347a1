"""Two arms from one robot file (``arms[i]`` naming one file with different hands): robosuite's
Baxter is one robot in MuJoCo (its torso and head once, both arms' joints) and one Rust arm
per chain; the shipped Baxter scene passes every level; arms of one file with other top bodies
(gym-aloha's two ViperX) or other base poses (two Pandas) stay robots of their own; two hands
that ride on one joint (Tiago's torso lift) are refused, naming both arms and the joint."""

import json
import subprocess
import sys

import mujoco
import pytest

from dualarm.spatial import scene3d

from .conftest import MODELS, one_line_2

SCENES = MODELS / "scenes"


@pytest.mark.unit
def test_baxter_from_its_one_file_is_one_robot():
    sc = scene3d.load_scene(SCENES / "baxter_box_rigid.json")
    arms = scene3d.arms_of(sc)
    assert scene3d.robots(sc, arms) == [0, 0] and scene3d.prefixes(sc, arms) == ["a0/", "a0/"]
    # each Rust arm is its own chain; the other arm's joints are off it
    assert arms[0].joint_names[0] == "right_s0" and arms[1].joint_names[0] == "left_s0"
    assert set(arms[1].joint_names) <= set(arms[0].info["locked_joints"])
    m, d, names = scene3d.mujoco_model(sc, 1e-4)
    bodies = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(m.nbody)]
    assert sum(b.endswith("/torso") for b in bodies) == 1, bodies
    assert not any(b.startswith("a1/") for b in bodies)
    # 14 arm joints, two pads (3 slides and a ball each), the object's free joint
    assert m.njnt == 14 + 2 * 4 + 1
    for i, arm in enumerate(arms):
        got = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"a0/{n}") for n in arm.joint_names]
        assert [int(m.jnt_qposadr[j]) for j in got] == names["qpos"][i]
        # MuJoCo's hand where the Rust arm puts it, at the solved grasp
        p, _ = arm.hand(sc.q[i])
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"a0/{sc.hands[i]}")
        assert abs(d.xpos[b] - p).max() < 1e-12


@pytest.mark.unit
def test_other_files_poses_or_top_bodies_stay_apart():
    for name in ("two_pandas_box_rigid", "two_viperx_box_rigid"):
        sc = scene3d.load_scene(SCENES / f"{name}.json")
        assert scene3d.robots(sc) == [0, 1], name


@pytest.mark.unit
def test_hands_on_one_trunk_are_refused(tmp_path, capsys):
    arm = "pkg:robosuite/models/assets/robots/tiago/robot.xml"
    doc = json.loads((SCENES / "baxter_box_rigid.json").read_text())
    doc["arms"] = [{"file": arm, "hand": "right_hand"}, {"file": arm, "hand": "left_hand"}]
    f = tmp_path / "tiago.json"
    f.write_text(json.dumps(doc))
    one_line_2(["validate", "--scene", str(f)], capsys, "tiago.json", "arms[0] and arms[1]",
               "torso_lift_joint", "right_hand, left_hand")  # fmt: skip
    # the same hand twice: every joint shared
    doc["arms"] = [{"file": "pkg:robosuite/models/assets/robots/baxter/robot.xml",
                    "hand": "left_hand"}] * 2  # fmt: skip
    f.write_text(json.dumps(doc))
    one_line_2(["validate", "--scene", str(f)], capsys, "tiago.json", "depend on joint left_s0")


@pytest.mark.e2e
def test_shipped_baxter_scene_passes_every_level(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "dualarm",
            "validate",
            "--quiet",
            "--out",
            str(tmp_path / "r"),
            "--scenario",
            str(SCENES / "baxter_box_rigid_rac.json"),
        ],  # fmt: skip
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "0 warn, 0 fail," in r.stdout, r.stdout[-2000:]


@pytest.mark.unit
def test_each_body_of_one_robot_is_one_parameter():
    # Baxter's bodies are in both arms' files; each is planted and named once, by the arm
    # whose chain carries it (the trunk by the first arm), and moves every arm's copy of it
    from dualarm.spatial.scene_suspects import owners, parameters

    sc = scene3d.load_scene(SCENES / "baxter_box_rigid.json")
    own = owners(sc)
    assert own[0]["right_wrist"] == own[1]["right_wrist"] == 0
    assert own[0]["left_wrist"] == own[1]["left_wrist"] == 1
    assert own[0]["torso"] == own[1]["torso"] == 0
    labels = [p.label for p, _ in parameters(sc)]
    targets = [lab.split(" ", 1)[1] for lab in labels if lab.startswith("arm")]
    assert len(targets) == len(set(targets)), "a MuJoCo body planted twice"
    assert "arm1 left_wrist mass" in labels and "arm0 left_wrist mass" not in labels
    # a trunk offset moves both arms' bases in the Rust model, as in MuJoCo's one body
    change = dict((p.label, c) for p, c in parameters(sc))["arm0 torso offset y"]
    _, moved = change(0.01)
    base = scene3d.arms_of(sc)
    for a in (0, 1):
        p0, _ = base[a].hand(sc.q[a])
        p1, _ = moved[a].hand(sc.q[a])
        assert abs(p1[1] - p0[1] - 0.01) < 1e-12, a
    # two robots of one file: every body of each, as before (two copies, two parameters)
    two = scene3d.load_scene(SCENES / "two_pandas_box_rigid.json")
    labels = [p.label for p, _ in parameters(two)]
    assert "arm0 link3 mass" in labels and "arm1 link3 mass" in labels


@pytest.mark.e2e
def test_l2_fails_a_tenth_of_a_percent_of_one_joints_damping_on_baxter():
    # MuJoCo's L2 runs a rigid grasp at a quarter of the Rust plant's step, its welds two of
    # those steps: their softness (L2's floor) 16 x smaller than at the full step, where this
    # change moved L2 to 1.24 x its budget (a warning, not caught) and now fails it
    from dualarm.spatial import scene_check
    from dualarm.spatial.scene_suspects import plant

    sc = scene3d.load_scene(SCENES / "baxter_box_rigid.json")
    assert scene_check.mujoco_dt(sc) == scene_check.DT / 4
    nominal = scene_check.l2_checks(sc, 0.05)
    assert [c.severity for c in nominal] == ["pass"] * 3, [c.detail for c in nominal]
    planted, edit = plant(sc, "arm0 right_s1 damping", 1e-3)
    checks = scene_check.l2_checks(planted, 0.05, rust_scene=sc, edit=edit)
    worst = max(c.value / c.budget for c in checks)
    assert any(c.severity == "fail" for c in checks) and worst > 2.0, worst
