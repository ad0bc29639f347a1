"""The 3-D closed loop on both plants (``dualarm.spatial.scene_control``,
``dualarm.spatial.spatial_suite``):
MuJoCo's state read as the controller sees the Rust plant's; L3 passes the shipped point-grasp
scenario cut short and fails it with 0.1 % more object mass in MuJoCo; the L4 scales; the
command's bad inputs exit 2 with one line."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from dualarm.gate.floor import WELD_K
from dualarm.spatial import scene3d, scene_control
from dualarm.spatial.arms import quat_matrix

from .conftest import MODELS
from .spatial_delegate import Delegate, Flipped, Raises

SCENES = MODELS / "scenes"


def _short(name: str, duration: float = 1.0) -> tuple[str, object]:
    """A shipped scenario cut to ``duration`` s (motion 0.2-0.8 s) and its scene."""
    f = SCENES / f"{name}.json"
    doc = json.loads(f.read_text())
    doc.update(duration=duration)
    doc["trajectory"].update(start=0.2, end=0.8)
    doc["internal"]["ramp"] = 0.2
    return json.dumps(doc), scene3d.load_scene(SCENES / doc["scene"])


@pytest.mark.e2e
def test_mujoco_is_read_as_the_rust_plant_is():
    # the object's twist in the world (MuJoCo's free joint keeps its angular velocity in the
    # body frame); each pad's wrench from its joints' springs: a slide stretched by s (hand
    # frame) pushes the object by -k s, turned into the world by the hand's rotation
    text, sc = _short("two_pandas_box_rigid_rac")
    ms = scene_control.MujocoScene(sc, 1e-4)
    w = np.array([0.3, -0.2, 0.5])
    r_o = quat_matrix(sc.quat)
    ms.d.qvel[ms.free_dof : ms.free_dof + 6] = np.r_[0.1, 0.0, -0.2, r_o.T @ w]
    s = np.array([1e-3, -2e-3, 5e-4])
    slide = [
        int(ms.m.jnt_qposadr[mujoco.mj_name2id(ms.m, mujoco.mjtObj.mjOBJ_JOINT, f"pad1_s{a}")])
        for a in range(3)
    ]
    ms.d.qpos[slide] = s
    mujoco.mj_forward(ms.m, ms.d)
    q, qd, pos, quat, twist, wrench, t = ms.measure()
    np.testing.assert_allclose(twist, np.r_[0.1, 0.0, -0.2, w], atol=1e-15)
    k_lin, d_lin = sc.compliance[1][:2]
    pad = ms.m.body("pad1").id
    r_h = ms.d.xmat[ms.m.body_parentid[pad]].reshape(3, 3) @ quat_matrix(ms.m.body_quat[pad])
    # the slides' rates are zero, so the dampers add nothing
    np.testing.assert_allclose(wrench[6:9], r_h @ (-k_lin * s), rtol=1e-12)
    np.testing.assert_allclose(wrench[:6], 0.0, atol=1e-12)


@pytest.mark.e2e
def test_l3_passes_the_nominal_run_and_fails_a_planted_object_mass():
    text, sc = _short("two_pandas_box_point_rac")
    checks = scene_control.l3_checks(scene_control.Sides.same(sc), text, "short.json", "short")
    bad = [c.name for c in checks if c.severity != "pass"]
    assert bad == [], bad
    heavier = dataclasses.replace(sc, mass=sc.mass * 1.001)
    planted = scene_control.Sides(rust=sc, mujoco=heavier)
    checks = scene_control.l3_checks(planted, text, "short.json", "short")
    failed = [c.name for c in checks if c.severity == "fail"]
    print(
        "0.1 % object mass:",
        [(c.name, f"{c.value / (c.budget / WELD_K):.1f}") for c in checks],
    )
    assert "L3 object position" in failed, failed


@pytest.mark.e2e
@pytest.mark.parametrize(
    "name",
    ["two_pandas_box_rigid_rac", "two_pandas_box_point_impedance", "three_pandas_box_rigid_rac"],
)
def test_the_native_loop_is_the_python_loop_to_the_bit(name):
    text, sc = _short(name, duration=0.3)
    sides = scene_control.Sides.same(sc)
    native = scene_control.mujoco_trace(sides, text, "s.json", loop="native")
    python = scene_control.mujoco_trace(sides, text, "s.json", loop="python")
    assert native.keys() == python.keys()
    for k in native:
        np.testing.assert_array_equal(native[k], python[k], err_msg=k)
    assert np.abs(native["V_I"]).max() > 1.0  # it squeezed: there was something to compare


@pytest.mark.unit
def test_force_scales():
    names = ["compression", "shear u", "shear v", "torsion", "bending u", "bending v"]
    s = scene_control.force_scales([10, 0, -2, 0.0, 0.5, 0], names)
    np.testing.assert_array_equal(s, [10, 10, 2, 0.5, 0.5, 0.5])
    s = scene_control.force_scales([10, 0, 0, 0, 0, 0], names)
    assert np.isnan(s[3:]).all() and (s[:3] == 10).all()


def _cli(*argv, cwd):
    return subprocess.run(
        [sys.executable, "-m", "dualarm.cli", *argv], capture_output=True, text=True, cwd=cwd
    )


@pytest.mark.e2e
def test_bad_3d_scenarios_exit_2_with_one_line(tmp_path):
    doc = json.loads((SCENES / "two_pandas_box_point_rac.json").read_text())
    doc["controller"]["kq"] = 1.0
    doc["trajectory"]["lfit"] = doc["trajectory"].pop("lift")  # the first typo is named
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    r = _cli(
        "validate",
        "--scene",
        str(SCENES / "two_pandas_box_point.json"),
        "--scenario",
        str(bad),
        "--out",
        "r",
        cwd=tmp_path,
    )
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    # as a planar file's: the JSON path, the value and the nearest valid key
    assert 'bad.json: trajectory.lfit = [0.0,0.0,0.1]: unknown key; did you mean "lift"?' in (
        r.stderr
    ), r.stderr
    assert not (tmp_path / "r").exists()
    r = _cli(
        "validate",
        "--scenario",
        str(SCENES / "two_pandas_box_point_rac.json"),
        "--scenario",
        str(MODELS / "paper_rac.json"),
        "--out",
        "r",
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "mixed" in r.stderr, r.stderr
    six = dict(doc)
    del six["controller"]["kq"]
    six["trajectory"]["lift"] = six["trajectory"].pop("lfit")
    six["internal"]["setpoint"] = [1.0] * 6
    bad.write_text(json.dumps(six))
    r = _cli(
        "validate",
        "--scenario",
        str(bad),
        "--scene",
        str(SCENES / "two_pandas_box_point.json"),
        "--out",
        "r",
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "internal.setpoint" in r.stderr, r.stderr


@pytest.mark.unit
def test_an_endless_3d_scenario_is_refused_by_size(tmp_path):
    r = _cli("validate", "--scene", str(SCENES / "two_pandas_box_point.json"), "--scenario",
             "/dev/zero", "--out", "r", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 2 and "not a regular file" in r.stderr, r.stderr  # a device: not read


@pytest.mark.unit
def test_a_3d_run_longer_than_the_period_bound_is_refused_before_it_starts(tmp_path):
    """The planar bound (1e6 control periods) holds in 3-D: duration 1e5 s at 1 kHz is refused
    naming the key, before any run (it ran on, memory growing about 3 MB/s)."""
    doc = json.loads((SCENES / "two_pandas_box_point_rac.json").read_text())
    doc["duration"] = 1e5
    f = tmp_path / "long.json"
    f.write_text(json.dumps(doc))
    r = _cli("validate", "--scene", str(SCENES / "two_pandas_box_point.json"), "--scenario",
             str(f), "--out", "r", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert "duration" in r.stderr and "at most 1e6 are allowed" in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and not (tmp_path / "r").exists()


@pytest.mark.unit
@pytest.mark.parametrize("grasp", ["rigid", "point"])
def test_the_scenario_s_scene_key_is_needed_without_scene(tmp_path, grasp):
    doc = json.loads((SCENES / f"two_pandas_box_{grasp}_rac.json").read_text())
    del doc["scene"]
    f = tmp_path / "s.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(Exception, match="scene"):
        scene_control.load_scenario(f)


@pytest.mark.e2e
@pytest.mark.parametrize("name", ["two_pandas_box_point", "baxter_box_rigid"])
def test_a_sweep_sample_is_one_model_on_both_plants(name):
    # a sample changes every carried body's inertial parameters, the grasp and the object on
    # both sides alike: L2 passes; the same sample with MuJoCo's edit left out fails. Baxter's
    # two arms are one robot: every arm's copy of a body takes one draw
    from dualarm.spatial import scene_check, scene_sweep

    sc = scene3d.load_scene(SCENES / f"{name}.json")
    doc = json.loads((SCENES / f"{name}_rac.json").read_text())
    sides, text, changes = scene_sweep.sample(sc, doc, seed=3, index=1)
    assert changes["arm parameters changed"] > 100
    again = scene_sweep.sample(sc, doc, seed=3, index=1)
    assert again[1] == text and again[2] == changes  # reproducible from (seed, index)

    def l2(edit):
        rust = scene_check.rust_run(sides.rust, scene_check.DT, 0.02, list(sides.arms))
        muj = scene_check.mujoco_run(sides.mujoco, scene_check.mujoco_dt(sides.mujoco), 0.02,
                                     scene_check.weld(sides.mujoco), edit)  # fmt: skip
        return max(float(np.abs(a[0] - b[0]).max()) for a, b in zip(rust, muj, strict=True))

    same, apart = l2(sides.edit), l2(None)
    assert same < 1e-8 and apart > 100 * same, (same, apart)


@pytest.mark.unit
def test_scene_sensitivity_classes_and_table():
    from dualarm.spatial import scene_sensitivity as ss

    assert [ss.klass(x) for x in ("arm0 link3 mass", "arm1 link2 com x", "arm0 link4 inertia 2",
            "arm0 link1 offset z", "arm0 joint2 armature", "arm1 joint7 damping", "hand0 k_lin",
            "pad1 mass", "object inertia y")] == ["mass", "com", "inertia", "offset", "armature",
            "damping", "grasp", "pad", "object"]  # fmt: skip
    rows = [
        {"parameter": "arm0 a mass", "class": "mass", "visible": True, "caught": True,
         "caught_l2": True, "named": True, "worst_l2": 9.0},
        {"parameter": "arm0 b mass", "class": "mass", "visible": True, "caught": False,
         "caught_l2": False, "worst_l2": 1.5, "worst_l3": 1.2},
        {"parameter": "arm0 c mass", "class": "mass", "visible": False, "caught": False,
         "caught_l2": False, "worst_l2": 0.3},
    ]  # fmt: skip
    t = ss.table(rows)
    assert t == {"mass": {"changes": 3, "visible": 2, "caught_l2": 1, "caught": 1, "named": 1}}
    md = ss.markdown({"scene": "s.json", "size": 1e-3, "arms": [0], "classes": t, "rows": rows,
                      "l3_scenario": "s_rac.json"})  # fmt: skip
    assert "| mass | 3 | 2 | 1 | 1 | 1 |" in md and "arm0 b mass" in md
    assert "arm0 c mass" not in md


@pytest.mark.e2e
def test_the_spatial_command_writes_its_report(tmp_path):
    text, _ = _short("two_pandas_box_point_impedance")
    doc = json.loads(text)
    doc["duration"], doc["internal"]["ramp"] = 0.6, 0.1
    doc["trajectory"].update(start=0.1, end=0.3)
    del doc["scene"]  # docs/scenes.md: needed only without --scene (it was demanded: exit 2)
    f = tmp_path / "short.json"
    f.write_text(json.dumps(doc))
    r = _cli("validate", "--scene", str(SCENES / "two_pandas_box_point.json"), "--scenario",
             str(f), "--out", "r", "--quiet", "--junit", "j.xml", cwd=tmp_path)  # fmt: skip
    # 0.6 s is too short for the 1 % claim after settling: L4 may fail, the rest must pass
    out = json.loads((tmp_path / "r" / "report.json").read_text())
    assert out["schema"] == "dualarm.report/3" and "model" not in out
    bad = [
        c["name"]
        for c in out["checks"]
        if c["severity"] == "fail" and c["level"] != "L4" and c["gate"]
    ]
    assert bad == [], bad
    # the point grasp's contact variant ran beside (realism, not gating) and was saved
    realism = [c for c in out["checks"] if not c["gate"]]
    assert any(c["name"] == "L3 contact run completed" for c in realism)
    assert (tmp_path / "r" / "short_mujoco-contact.npz").is_file()
    assert r.returncode in (0, 1), r.stderr
    # the 3-D frames need an OpenGL context (headless EGL); without one the report says why
    entry = out["spatial"]["scenarios"][0]
    drawn = [] if entry["frames_missing"] else ["short_frames.png"]
    for name in ["report.html", "short.png", "short_rust.npz", "short_mujoco.npz", *drawn]:
        assert (tmp_path / "r" / name).is_file(), name
    assert (tmp_path / "j.xml").is_file()
    from dualarm.outputs.staging import check_replaceable

    check_replaceable(tmp_path / "r", "report")  # a second run may replace it
    # `dualarm report` draws the same page and figures again from report.json and the traces
    # (it refused 3-D reports); the report conforms to its published schema
    from dualarm.outputs.report import validate_schema

    assert validate_schema(out) == []
    rep = tmp_path / "r"
    drawn_files = ["report.html", "short.png", *drawn]
    before = {n: (rep / n).read_bytes() for n in drawn_files}
    for n in drawn_files:
        (rep / n).unlink()
    r = _cli("report", str(rep), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert {n: (rep / n).read_bytes() for n in drawn_files} == before
    # an entry naming a file outside the folder is refused before anything is written
    bad = dict(out, spatial={"scenarios": [dict(entry, traces=["../../etc/passwd.npz"])]})
    (rep / "report.json").write_text(json.dumps(bad))
    r = _cli("report", str(rep), cwd=tmp_path)
    assert r.returncode == 2 and "report.json" in r.stderr and r.stderr.count("\n") == 1


@pytest.mark.e2e
def test_the_contact_variant_holds_the_box_with_calibrated_springs():
    # point grasp: sphere fingertips on the box faces, MuJoCo's friction; both plants start
    # squeezed. The normal force over the penetration is the hand's k_lin (the calibration),
    # the force on the object pushes inward (compression > 0: a wrong sign of the reading would
    # make the squeeze loop run away), the box stays gripped and never slips
    text, sc = _short("two_pandas_box_point_rac")
    traces = {}
    checks = scene_control.contact_checks(scene_control.Sides.same(sc), text, "s.json", "s", traces)
    by = {c.name: c for c in checks}
    assert all(not c.gate for c in checks)
    assert by["L3 contact run completed"].severity == "pass"
    con = traces["mujoco-contact"]
    k_lin = sc.compliance[0][0]
    f = con["V_I"][-200:, 0]
    depth = con["delta"][-200:].mean(axis=1)
    np.testing.assert_allclose(f / depth, k_lin, rtol=0.01)
    assert f.min() > 9.0  # the setpoint is 10 N
    assert by["L4 mujoco-contact squeeze kept"].severity == "pass"
    assert by["L4 mujoco-contact friction cone use"].severity == "pass"
    assert by["L3 contact object position"].value < 5e-3
    # the same scenario on a rigid grasp: not applicable (patch contacts are not built)
    text, sc = _short("two_pandas_box_rigid_rac")
    (c,) = scene_control.contact_checks(scene_control.Sides.same(sc), text, "s.json", "s")
    assert c.severity == "na" and "rigid" in c.na


@pytest.mark.unit
def test_the_attitude_difference_leaves_out_the_spin_about_the_line():
    def about(axis, angle):
        axis = np.asarray(axis, float) / np.linalg.norm(axis)
        return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]

    def mul(a, b):
        out = np.zeros(4)
        mujoco.mju_mulQuat(out, a, b)
        return out

    qb = about([0.3, 0.2, 1.0], 0.7)
    line = np.array([0.0, 1.0, 0.0])  # object frame
    spun = mul(qb, about(line, 2.6))  # a large free spin about the line
    tilt = np.cross(quat_matrix(qb) @ line, [1.0, 0.0, 0.0])
    tilted = mul(about(tilt, 0.01), spun)  # and 10 mrad about an axis across it
    got = scene_control._swing_angles(np.array([spun, tilted]), np.array([qb, qb]), line)
    np.testing.assert_allclose(got, [0.0, 0.01], atol=1e-12)


@pytest.mark.e2e
@pytest.mark.parametrize("name", ["two_pandas_box_point_rac", "two_pandas_box_rigid_impedance"])
def test_your_own_3d_controller_runs_as_the_built_in_ones(name):
    text, sc = _short(name, duration=0.3)
    sides = scene_control.Sides.same(sc)
    s = scene_control.setup(sides, text, "s.json")
    assert s.joints == (7, 7) and s.wrench == (6 if str(sc.grasp) == "point" else 12)
    ctl = scene_control.controller(sides, text, "s.json", Delegate)
    assert ctl.kind == "python"
    for run in (scene_control.rust_trace, scene_control.mujoco_trace):
        mine = run(sides, text, "s.json", user=Delegate)
        theirs = run(sides, text, "s.json")
        assert mine.keys() == theirs.keys()
        # the observer's diagnostics too; equal to round-off (the attitude handed over in x
        # is normalised once more by the delegate's step: a last bit, then its echo). The
        # null velocities per arm by their size: a null basis of r = 4 is only defined up to
        # a rotation, which round-off may turn
        r = mine["n_dot"].shape[1] // 2
        for tr in (mine, theirs):
            for k in ("n_dot", "n_dot_d"):
                tr[k] = np.linalg.norm(tr[k].reshape(len(tr[k]), 2, r), axis=2)
        for k in mine:
            np.testing.assert_allclose(
                mine[k],
                theirs[k],
                rtol=0,
                atol=1e-9 * max(1.0, np.abs(theirs[k]).max()),
                err_msg=f"{run.__name__} {k}",
            )
        assert np.array_equal(mine["t"], theirs["t"])
        flipped = run(sides, text, "s.json", user=Flipped)
        assert np.abs(flipped["V_I"] - theirs["V_I"]).max() > 1.0


@pytest.mark.e2e
def test_a_3d_controller_that_raises_or_returns_the_wrong_size_is_named():

    text, sc = _short("two_pandas_box_point_rac")
    sides = scene_control.Sides.same(sc)

    class Short(Delegate):
        def step(self, t, x, v, F):  # noqa: N803
            return super().step(t, x, v, F)[:-1]

    # the run stops at the refused step (it raises after 50 ms: the 50 rows before it kept),
    # the trace saying why
    tr = scene_control.rust_trace(sides, text, "s.json", user=Raises)
    assert "user controller raised RuntimeError: my bug" in tr["failure"]
    assert len(tr["t"]) == 50
    tr = scene_control.mujoco_trace(sides, text, "s.json", user=Short)
    assert "user controller's tau: expected 14 values, got 13" in tr["failure"]
    # the Python loop (the contact variant's) stops as the native one, with the same words
    py = scene_control.mujoco_trace(sides, text, "s.json", loop="python", user=Short)
    assert py["failure"] == tr["failure"] and len(py["t"]) == len(tr["t"])


@pytest.mark.e2e
def test_your_own_3d_controller_through_the_command(tmp_path):
    # in a process of its own (dualarm.isolation), every level: the flipped wrench fails the
    # gate (exit 1). A user's controller passing it through this command is the README's
    # `--controller examples/spatial_pd_controller.py:SpatialPD` (tests/test_readme.py)
    text, _ = _short("two_pandas_box_point_rac")
    doc = json.loads(text)
    doc["duration"] = 2.0
    f = tmp_path / "short.json"
    f.write_text(json.dumps(doc))
    ctl = f"{Path(__file__).parent / 'spatial_delegate.py'}:Flipped"
    r = _cli("validate", "--scene", str(SCENES / "two_pandas_box_point.json"), "--scenario",
             str(f), "--out", "F", "--quiet", "--controller", ctl, cwd=tmp_path)  # fmt: skip
    out = json.loads((tmp_path / "F" / "report.json").read_text())
    assert out["controller"] == ctl
    failed = [c["name"] for c in out["checks"] if c["severity"] == "fail" and c["gate"]]
    assert r.returncode == 1, (failed, r.stderr)
    # the squeeze loop runs away: the run ends, one failed check says why
    (why,) = [c["detail"] for c in out["checks"] if c["name"] == "L3 run completed"]
    assert failed == ["L3 run completed"] and why, out["checks"]


@pytest.mark.e2e
def test_the_example_3d_controller_meets_the_claims():
    # examples/spatial_pd_controller.py: written on the package's arm functions and numpy,
    # not on the core's controllers; on the Rust plant it settles the squeeze within 1 % and
    # the pose within L4's budgets. With its wrench reading's sign flipped it does not
    import importlib.util

    path = Path(__file__).parents[1] / "examples" / "spatial_pd_controller.py"
    spec = importlib.util.spec_from_file_location("spatial_pd_controller", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)

    class Flip(mod.SpatialPD):
        def step(self, t, x, v, F):  # noqa: N803
            return super().step(t, x, v, -F)

    f = SCENES / "two_pandas_box_point_rac.json"
    text, scene_file = scene_control.load_scenario(f)
    sides = scene_control.Sides.same(scene3d.load_scene(scene_file))
    ctl = scene_control.controller(sides, text, str(f))
    scales = scene_control.force_scales(json.loads(text)["internal"]["setpoint"], ["compression"])
    verdicts = {}
    for cls in (mod.SpatialPD, Flip):
        try:
            tr = scene_control.rust_trace(sides, text, str(f), user=cls)
        except Exception as e:  # noqa: BLE001 -- a run that ends is a failed claim
            verdicts[cls.__name__] = [f"run ended: {e}"]
            continue
        axis = scene_control._end_axis(scene_control.controller(sides, text, str(f)), tr)
        checks = scene_control.claim_checks("rust", tr, ctl.dt, scales, axis, "pd")
        verdicts[cls.__name__] = [c.name for c in checks if c.severity != "pass"]
    assert verdicts["SpatialPD"] == [], verdicts
    assert verdicts["Flip"], verdicts


@pytest.mark.e2e
def test_simulate_runs_a_3d_scenario_on_each_plant(tmp_path):
    text, _ = _short("two_pandas_box_point_rac")
    doc = json.loads(text)
    doc["duration"] = 0.2
    doc["scene"] = str(SCENES / "two_pandas_box_point.json")
    f = tmp_path / "s.json"
    f.write_text(json.dumps(doc))
    runs = {"rust.npz": ["--plant", "rust"], "pads.csv": ["--plant", "mujoco"],
            "contact.npz": ["--plant", "mujoco", "--variant", "contact"]}  # fmt: skip
    for out, argv in runs.items():
        r = _cli("simulate", str(f), *argv, "-o", out, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        # the Panda's first three axes meet: eq. (9)'s Z from them has no rank (Z = N^T)
        assert "singular fallback in 100 % / 100 % of the periods" in r.stdout, r.stdout
    rust = np.load(tmp_path / "rust.npz")
    assert rust["q"].shape == (200, 14) and rust["F"].shape == (200, 6)
    contact = np.load(tmp_path / "contact.npz")
    assert (contact["delta"] > 0).all()  # started squeezed, kept
    lines = (tmp_path / "pads.csv").read_text().splitlines()
    assert len(lines) == 201 and lines[0].startswith("t [s],q[0] [rad")
    row = [float(x) for x in lines[-1].split(",")]
    np.testing.assert_allclose(row[1:15], rust["q"][-1], atol=1e-6)  # the plants agree
    # the files describe themselves as a planar trace's do: units per column, the failure
    from dualarm.outputs.trace import load

    tr = load(tmp_path / "rust.npz")
    assert tr.spatial and tr.failure is None and tr.units("e") == ["m"] * 3 + ["rad"] * 3
    assert lines[0].split(",")[-1] == "fallback[1] [1]" and "F[0] [N]" in lines[0]
    # a controller that raises at 50 ms: exit 1 naming it; the rows before it kept, as planar
    here = Path(__file__).parent / "spatial_delegate.py"
    r = _cli("simulate", str(f), "--controller", f"{here}:Raises", "-o", "x.npz", cwd=tmp_path)
    assert r.returncode == 1 and "my bug" in r.stdout, (r.stdout, r.stderr)
    tr = load(tmp_path / "x.npz")
    assert "my bug" in tr.failure and 40 <= len(tr["t"]) <= 60, (tr.failure, len(tr["t"]))


@pytest.mark.unit
def test_a_verdict_line_prints_the_digits_that_show_why(capsys):
    """A 3-D null-motion claim that warned at a ratio of 0.999986 printed ``1.00e+00 >=
    1e+00``: the line now shows the digits that differ, and a warning says its detail."""
    from dualarm.gate.checks import Check
    from dualarm.spatial.arm_check import print_checks

    c = Check("L4 rust null motion raises w", "L4", 0.999986, 1.0, "1", "s", "effect -1.4e-05",
              kind="min")  # fmt: skip
    ok = Check("L3 q", "L3", 3.2e-5, 1e-4, "rad", "s")
    print_checks([c, ok])
    out = capsys.readouterr().out.splitlines()
    assert c.severity == "warn" and "9.9999e-01 >= 1.0000e+00" in out[1], out
    assert out[2].strip() == "effect -1.4e-05"
    assert out[3].endswith("3.20e-05 <= 1e-04"), out


# -- one set of verbs for planar and 3-D -------------------------------------------------------


@pytest.mark.e2e
def test_sweep_sensitivity_and_validate_take_3d_inputs_and_the_retired_verbs_say_so(tmp_path):
    """``sweep`` of a 3-D scenario is ``scene-sweep``'s run (the same sweep.json but for its
    timings), ``validate --scene SCENE`` alone is ``check-scene``'s; the retired names still
    work and print the command that replaces them."""
    rac = str(SCENES / "two_pandas_box_point_rac.json")
    r = _cli("sweep", rac, "--samples", "1", "--levels", "l2", "--out", "new", "--quiet",
             cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "is now" not in r.stderr
    r = _cli("scene-sweep", rac, "--samples", "1", "--levels", "l2", "--out", "old", "--quiet",
             cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "`dualarm scene-sweep SCENARIO` is now `dualarm sweep SCENARIO`" in r.stderr

    def untimed(doc):
        if isinstance(doc, dict):
            return {k: untimed(v) for k, v in doc.items() if not k.endswith(("wall_s", "_s"))}
        return [untimed(v) for v in doc] if isinstance(doc, list) else doc

    new, old = (json.loads((tmp_path / d / "sweep.json").read_text()) for d in ("new", "old"))
    assert untimed(new) == untimed(old) and new["samples_done"] == 1
    # --sample K: sample K of the sweep alone (3-D samples have no file to reproduce them)
    r = _cli("sweep", rac, "--sample", "0", "--levels", "l2", "--out", "one", "--quiet",
             cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    one = json.loads((tmp_path / "one" / "sweep.json").read_text())
    assert one["sample"] == 0 and untimed(one["results"]) == untimed(new["results"])
    # the one sweep document of both dimensions (its schema, its page and figure)
    from dualarm.outputs.output_schemas import SWEEP, conforms

    assert new["schema"] == "dualarm.sweep/2" and conforms(new, SWEEP) == []
    assert new["gate"] == "pass" and new["levels"] == ["L2"] and new["results"][0]["params"]
    assert set(new["ratio_to_floor"]) == {c["name"] for c in new["results"][0]["checks"]}
    assert (tmp_path / "new" / "report.html").is_file()
    assert not list((tmp_path / "new").glob("worst_*.json"))  # no file reproduces a 3-D sample
    # the scene alone: its L1 and L2 (check-scene's 1000 random states) in the one report
    r = _cli("validate", "--scene", str(SCENES / "two_pandas_box_point.json"), "--out", "sc",
             cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "sc" / "report.json").read_text())
    assert doc["schema"] == "dualarm.report/3" and doc["spatial"]["scenarios"] == []
    assert {c["level"] for c in doc["checks"]} == {"L1", "L2"}
    assert (tmp_path / "sc" / "report.html").is_file()


@pytest.mark.unit
@pytest.mark.parametrize(
    "argv,says",
    [
        (["sweep", "{rac3}", "--ranges", "r.json"], "--ranges: planar scenarios only"),
        (
            ["sweep", "{rac3}", "--ranges", "r.json", "--max-fail-rate", "0.5"],
            "--ranges, --max-fail-rate: planar",
        ),
        (["sweep", "{rac}", "--levels", "l2"], "--levels: for a 3-D scenario only"),
        (
            ["sensitivity", "--scene", "{scene}", "--sizes", "1e-3"],
            "--sizes: planar scenarios only",
        ),
        (["sensitivity", "--size", "1e-2"], "--size: with --scene only"),
    ],
)
def test_an_option_of_the_other_dimension_is_refused_by_name(tmp_path, argv, says):
    subst = {"rac3": str(SCENES / "two_pandas_box_point_rac.json"), "scene": "two_pandas_box_point",
             "rac": str(MODELS / "paper_rac.json")}  # fmt: skip
    r = _cli(*[a.format(**subst) for a in argv], "--out", "o", cwd=tmp_path)
    assert r.returncode == 2 and says in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.e2e
def test_a_3d_sweep_runs_on_a_dask_cluster_and_in_threads_with_the_serial_results(tmp_path):
    """``dualarm sweep`` of a 3-D scenario on a real Dask scheduler (two worker processes over
    TCP loopback) and in two threads: every sample's perturbation and check values are the
    serial run's."""
    from dualarm.cli import main

    distributed = pytest.importorskip("distributed")
    rac = str(SCENES / "two_pandas_box_point_rac.json")
    argv = ["sweep", rac, "--samples", "2", "--levels", "l2", "--quiet"]

    def values(folder):
        doc = json.loads((tmp_path / folder / "sweep.json").read_text())
        return [(r["index"], r["params"], [(c["name"], c["value"]) for c in r["checks"]])
                for r in doc["results"]], doc  # fmt: skip

    assert main([*argv, "--out", str(tmp_path / "serial")]) == 0
    assert main([*argv, "--threads", "2", "--out", str(tmp_path / "threads")]) == 0
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        sched = ["--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "dask")]
        assert main([*argv, *sched]) == 0
    serial, _ = values("serial")
    threaded, tdoc = values("threads")
    dask, ddoc = values("dask")
    assert len(serial) == 2 and threaded == serial and dask == serial
    assert tdoc["threads"] == 2 and ddoc["scheduler"].startswith("tcp://127.0.0.1:")


@pytest.mark.e2e
def test_an_interrupted_3d_sweep_with_no_finished_sample_writes_nothing(tmp_path, monkeypatch):
    """Interrupted before any sample finished: exit 130, nothing written (a 0-sample sweep.json
    replaced an earlier one)."""
    from dualarm.cli import main
    from dualarm.spatial import scene_sweep

    def interrupted(task):
        raise KeyboardInterrupt

    monkeypatch.setattr(scene_sweep, "run_sample", interrupted)
    out = tmp_path / "o"
    rac = str(SCENES / "two_pandas_box_point_rac.json")
    assert main(["sweep", rac, "--samples", "2", "--jobs", "1", "--out", str(out)]) == 130
    assert not out.exists()


@pytest.mark.unit
def test_a_shipped_3d_scenario_is_found_by_its_name(tmp_path, monkeypatch):
    """``dualarm sweep two_pandas_box_point_rac`` as ``sweep paper_rac`` works (it read
    "cannot read: No such file" from an installed wheel)."""
    from dualarm.paths import MODELS as SHIPPED
    from dualarm.paths import scenario_path

    monkeypatch.chdir(tmp_path)
    for name in ("two_pandas_box_point_rac", "two_pandas_box_point_rac.json"):
        assert scenario_path(name) == SHIPPED / "scenes" / "two_pandas_box_point_rac.json"
    assert scenario_path("paper_rac") == SHIPPED / "paper_rac.json"
    assert scenario_path("nope") == Path("nope")


@pytest.mark.e2e
def test_a_3d_run_that_diverges_is_a_failed_check_with_its_rows_kept(tmp_path):
    # the one loop's divergence test in 3-D: a 3 m lift in 0.2 s drives the joint rates past
    # their bound; the run stops there on both plants, keeps its rows (saved and drawn) and
    # the gate fails on "L3 run completed" (exit 1; it was exit 2, "simulation failed")
    doc = json.loads((SCENES / "two_pandas_box_rigid_rac.json").read_text())
    doc.update(duration=1.0, scene=str(SCENES / "two_pandas_box_rigid.json"))
    doc["trajectory"].update(lift=[0.0, 0.0, 3.0], start=0.1, end=0.3)
    f = tmp_path / "fast.json"
    f.write_text(json.dumps(doc))
    r = _cli("validate", "--scenario", str(f), "--out", "r", "--quiet", cwd=tmp_path)
    assert r.returncode == 1, r.stdout + r.stderr
    out = json.loads((tmp_path / "r" / "report.json").read_text())
    (done,) = [c for c in out["checks"] if c["name"] == "L3 run completed"]
    assert done["severity"] == "fail" and "rust: diverged at t = " in done["detail"]
    assert 0.5 < done["value"] < 1.0  # stopped part of the way
    rust = np.load(tmp_path / "r" / "fast_rust.npz")
    beyond = max(np.abs(rust["qd"][-1]).max() / 100.0, np.abs(rust["e"][-1]).max() / 0.5)
    assert 10 < len(rust["t"]) < 1000 and beyond > 1.0  # the last row failed the test
    # MuJoCo's Python loop (the contact variant's) applies the core's test too: the same stop,
    # the same rows as the native loop
    text = f.read_text()
    sides = scene_control.Sides.same(scene3d.load_scene(SCENES / "two_pandas_box_rigid.json"))
    native = scene_control.mujoco_trace(sides, text, str(f))
    python = scene_control.mujoco_trace(sides, text, str(f), loop="python")
    assert native["failure"].startswith("diverged at t = "), native["failure"]
    assert python.keys() == native.keys() and python["failure"] == native["failure"]
    for k in native.keys() - {"failure"}:
        np.testing.assert_array_equal(python[k], native[k], err_msg=k)
    # the same scenario at its shipped speed runs through: the divergence test is not a
    # false alarm (the shipped runs end within 2 mm of their pose)
    text, sc = _short("two_pandas_box_rigid_rac", 0.6)
    tr = scene_control.rust_trace(scene_control.Sides.same(sc), text, "s.json")
    assert "failure" not in tr and len(tr["t"]) == 600


@pytest.mark.e2e
def test_suite_spatial_runs_your_controller(tmp_path):
    # --suite spatial --controller runs yours on the shipped scenarios: one that cannot load is
    # bad input at once (it was once ignored, and the suite ran the scenarios' own)
    r = _cli("validate", "--suite", "spatial", "--controller", "no_such_module:Ctl", "--out",
             "o", "--quiet", cwd=tmp_path)  # fmt: skip
    assert r.returncode == 2 and "no_such_module" in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and not (tmp_path / "o").exists()


@pytest.mark.unit
def test_one_controller_class_for_both_dimensions_and_its_refusals():
    """``_core.Controller`` is the planar and the 3-D controller, stepped with the protocol of
    user controllers (``x = [q, p, quat]``, ``v = [q_dot, twist]``); a method of the other
    dimension, a wrongly sized ``x`` or an attitude that is not a unit quaternion is refused
    and the last step's torques, diagnostics and divergence flag stay."""
    from dualarm import _core

    text, scene = _short("two_pandas_box_point_rac")
    sides = scene_control.Sides.same(scene)
    ctl = scene_control.controller(sides, text, "s.json")
    planar = _core.Controller(_core.load_scenario(MODELS / "paper_rac.json"))
    assert type(ctl) is type(planar) and (ctl.dim, planar.dim) == (3, 2)
    assert ctl.internal_names == ["compression"] and planar.kind == ctl.kind == "rac"
    st = scene3d.rust_plant(scene).state()
    q, qd = np.concatenate(st["q"]), np.concatenate(st["qd"])
    x, v = np.concatenate([q, st["pos"], st["quat"]]), np.concatenate([qd, st["twist"]])
    tau, diag = ctl.step(0.0, x, v, np.zeros(6))
    assert tau.shape == (q.size,) and np.isfinite(tau).all() and not ctl.diverged()
    before = {k: np.asarray(val, float) for k, val in ctl.diagnostics().items()}
    bad_quat = x.copy()
    bad_quat[-4:] *= 1.01
    with pytest.raises(ValueError, match="unit quaternion"):
        ctl.step(0.001, bad_quat, v, np.zeros(6))
    from dualarm.errors import DimensionError

    with pytest.raises(DimensionError, match="x"):
        ctl.step(0.001, x[:-1], v, np.zeros(6))
    with pytest.raises(ValueError, match="planar"):
        ctl.step_into(0.001, x, v, np.zeros(6), np.zeros(q.size))
    with pytest.raises(ValueError, match="3-D"):
        planar.uncontrolled()
    after = {k: np.asarray(val, float) for k, val in ctl.diagnostics().items()}
    assert after.keys() == before.keys()
    for k in before:
        np.testing.assert_array_equal(after[k], before[k])
    np.testing.assert_array_equal(ctl.step(0.0, x, v, np.zeros(6))[0], tau)  # integrals kept


@pytest.mark.unit
def test_the_null_motion_claim_leaves_out_an_arm_it_cannot_see():
    # each arm's final manipulability over the kappa = 0 run's; the noise: how far the two
    # plants' kappa = 0 runs end apart. An arm within it (at its self-motion's maximum) can
    # show nothing and is left out, named; every arm within it: not applicable; an arm
    # lowered beyond it (null motion of the wrong sign) is seen; NaN fails
    check = scene_control.null_motion_check
    c = check("rust", np.array([1.0 + 1e-3, 1.0 + 2e-3]), 1e-9, "s")
    assert c.severity == "pass" and c.value == 1.0 + 1e-3 and "left out" not in c.detail
    c = check("rust", np.array([1.0 - 1.3e-8, 1.0 + 4.9e-5, 1.0 + 2.9e-5]), 3.7e-7, "s")
    assert c.severity == "pass" and c.value == 1.0 + 2.9e-5
    assert "left out, within it: arm 1" in c.detail and "(2 of 3)" in c.detail
    c = check("rust", np.array([1.0 - 1e-6, 1.0 + 4.9e-5]), 3.7e-7, "s")
    assert c.severity != "pass" and c.value == 1.0 - 1e-6  # lowered beyond the noise
    c = check("rust", np.array([1.0 + 1e-10, 1.0 - 2e-10]), 3.7e-7, "s")
    assert c.severity == "na" and "not visible" in c.detail
    for bad in (np.array([np.nan, 1.0 + 1e-3]), np.array([np.inf, 1.0])):
        assert check("rust", bad, 1e-9, "s").severity == "fail"
    assert check("rust", np.array([1.0 + 1e-3, 1.1]), float("nan"), "s").severity == "fail"
