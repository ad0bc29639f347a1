"""Two real arms holding one object in 3-D on both plants (``dualarm.spatial.scene3d``): the Rust
reference plant against the MuJoCo model of the same scene built from robosuite's Panda files
(attached at two base poses by ``mujoco.MjSpec``), both free under gravity with zero torque for
50 ms (the arms sag 0.04 rad holding a 1.2 kg box).

The two plants differ by the weld's softness alone: halving the weld's time constant divides
the difference by four (measured 3.87 rigid, 3.97 point), and at MuJoCo's stiff setting it is
1.0e-8 rad (rigid) and 4.5e-11 rad (point). A planted 0.1 % error on the Rust side in the
object's mass shows as 15x (rigid) and 3000x (point) that floor, in the grasp's stiffness as
6.6x and 1500x."""

import dataclasses
import os
from pathlib import Path

import mujoco
import numpy as np
import pytest

from dualarm.spatial import scene3d
from tests.test_arms import _robosuite

from .conftest import ROOT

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
        p.step([zero, zero], dt, 50)
        for _ in range(50):
            mujoco.mj_step(m, d)
        st = p.state()
        for i in range(2):
            worst = max(worst, float(np.abs(st["q"][i] - d.qpos[names["qpos"][i]]).max()))
    return worst


@pytest.mark.e2e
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


# -- the scene file ---------------------------------------------------------------------------

SCENES = __import__("pathlib").Path(__file__).resolve().parents[1] / "models" / "scenes"


@pytest.mark.e2e
@pytest.mark.parametrize("grasp", ["rigid", "point"])
def test_the_shipped_scenes_load_with_the_springs_at_rest(grasp):
    sc = scene3d.load_scene(SCENES / f"two_pandas_box_{grasp}.json")
    arms = scene3d.arms_of(sc)
    for arm, q in zip(arms, sc.q, strict=True):
        lo, hi = arm.limits.T
        assert np.all(lo <= q) and np.all(q <= hi)
    assert np.abs(scene3d.rust_plant(sc).wrenches()).max() < 1e-6  # N: the IK's 1e-10 m
    m, d, _ = scene3d.mujoco_model(sc, 1e-4)
    assert np.abs(d.efc_pos).max() < 1e-10
    assert _difference(sc, sc, steps=200) < 1e-8


def _write(tmp_path, edit):
    doc = __import__("json").loads((SCENES / "two_pandas_box_rigid.json").read_text())
    edit(doc)
    f = tmp_path / "scene.json"
    f.write_text(__import__("json").dumps(doc))
    return f


@pytest.mark.unit
def test_bad_scenes_are_named(tmp_path):
    from dualarm.errors import ModelError, UnreachableError, ValidationError

    def typo(d):
        d["object"]["mas"] = 1.0

    with pytest.raises(ValidationError, match=r"object\.mas: unknown key; did you mean 'mass'"):
        scene3d.load_scene(_write(tmp_path, typo))

    def both(d):
        d["object"]["inertia"] = [[1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 1e-3]]

    with pytest.raises(ModelError, match="either inertia"):
        scene3d.load_scene(_write(tmp_path, both))

    def far(d):
        d["object"]["pos"] = [3.0, 0.0, 0.35]

    with pytest.raises(UnreachableError, match=r"arms\[0\] \(robot.xml\): hand pose unreachable"):
        scene3d.load_scene(_write(tmp_path, far))

    def missing(d):
        del d["grasp"]["compliance"]

    with pytest.raises(ModelError, match=r"grasp\.compliance: missing"):
        scene3d.load_scene(_write(tmp_path, missing))

    def nopkg(d):
        d["arms"][0]["file"] = "pkg:no_such_package/robot.xml"

    with pytest.raises(ModelError, match="no installed package 'no_such_package'"):
        scene3d.load_scene(_write(tmp_path, nopkg))


@pytest.mark.e2e
@pytest.mark.parametrize("grasp", ["rigid", "point"])
def test_the_grasp_springs_are_mujocos_on_random_states(grasp):
    """L1 of the springs: the Rust pad wrenches against MuJoCo's pad-joint passive forces on
    100 random states (measured floor 5.1e-13 rigid, 3.2e-13 point, relative to ~50 N: round-off
    of the hands' kinematics times k = 5e3 N/m); a 0.1 % error in one stiffness on the Rust
    side shows as 1e-3."""
    sc = scene3d.load_scene(SCENES / f"two_pandas_box_{grasp}.json")
    got = scene3d.spring_check(sc, 100, seed=1)
    assert got["wrench"] < 1e-11 and got["pad velocity"] < 1e-12, got
    c = list(sc.compliance[1])
    c[0] *= 1.001
    # the Rust plant reads the wrong stiffness, MuJoCo the scene's
    wrong = scene3d.spring_check(dataclasses.replace(sc, compliance=(sc.compliance[0], tuple(c))),
                                 20, seed=1, mujoco_scene=sc)  # fmt: skip
    assert wrong["wrench"] > 1e-5, wrong


@pytest.mark.e2e
def test_check_scene_passes_the_shipped_scenes_and_fails_a_planted_error(tmp_path, capsys):
    """``dualarm check-scene``: every L1 and L2 check passes on both shipped scenes (L2's
    difference is 1.0 x its measured floor: the weld's), and the Rust plant with the object's
    mass 0.1 % off fails L2 (about 30 x the floor, the budget 4 x)."""
    from dualarm.cli import main
    from dualarm.spatial import scene_check

    for grasp in ("rigid", "point"):
        out = tmp_path / grasp
        argv = ["check-scene", str(SCENES / f"two_pandas_box_{grasp}.json"), "--states", "100",
                "--out", str(out), "--junit", str(tmp_path / f"{grasp}.xml")]  # fmt: skip
        assert main(argv) == 0
        doc = __import__("json").loads((out / "scene_check.json").read_text())
        assert doc["summary"]["gate"]["fail"] == 0 and len(doc["checks"]) == 19
    assert "PASS  L2 free chain joints" in capsys.readouterr().out
    sc = scene3d.load_scene(SCENES / "two_pandas_box_rigid.json")
    wrong = scene_check.l2_checks(
        sc, 0.05, rust_scene=dataclasses.replace(sc, mass=sc.mass * 1.001)
    )
    assert any(c.severity == "fail" for c in wrong), [(c.name, c.value, c.budget) for c in wrong]


@pytest.mark.unit
def test_check_arm_places_the_reference_at_the_base_pose():
    """An arm checked at a tilted base pose: MuJoCo's reference is carried into the world and
    its gravity turned into the base frame, so the check passes (it failed before)."""
    from dualarm.spatial import arm_check

    c, s = np.cos(0.4), np.sin(0.4)
    checks, _, _ = arm_check.run(_robosuite("panda"), "right_hand", 50, 0, (0.5, 0.1, -0.2),
                                 (c, 0.0, s, 0.0))  # fmt: skip
    assert all(ch.severity in ("pass", "na") for ch in checks), [
        (ch.name, ch.value) for ch in checks
    ]


@pytest.mark.e2e
def test_mujoco_writes_no_log_file_into_the_working_folder_on_a_3d_command(tmp_path):
    """A 3-D command whose MuJoCo runs warn (an object of 1e308 kg) leaves no MUJOCO_LOG.TXT
    in the working folder (MuJoCo's default warning handler appends to it: 476 KB once), in a
    process of its own (the handler is process-wide)."""
    import json
    import subprocess
    import sys

    doc = json.loads((SCENES / "two_pandas_box_point.json").read_text())
    doc["object"]["mass"] = 1e308
    scene = tmp_path / "heavy.json"
    scene.write_text(json.dumps(doc))
    work = tmp_path / "work"
    work.mkdir()
    argv = [sys.executable, "-m", "dualarm.cli", "check-scene", str(scene), "--states", "5",
            "--duration", "0.005"]  # fmt: skip
    r = subprocess.run(argv, cwd=work, capture_output=True, text=True, timeout=300)
    assert r.returncode in (1, 2), r.stderr
    assert "Traceback" not in r.stderr
    assert list(work.iterdir()) == [], r.stderr


def _edit(path, value):
    """A scene edit setting the key at ``path`` (a tuple of keys and indices) to ``value``."""

    def edit(d):
        for k in path[:-1]:
            d = d[k]
        d[path[-1]] = value

    return edit


@pytest.mark.unit
@pytest.mark.parametrize(
    "path,value,key",
    [
        (("object", "mass"), 1e999, "object.mass"),  # Infinity
        (("object", "mass"), -1.0, "object.mass"),
        (("object", "box"), [0.12, -0.25, 0.12], "object.box"),
        (("object", "box"), [1e308, 1e308, 1e308], "object.box"),  # the inertia overflows
        (("object", "pos"), [0.0, 1e999, 0.3], "object.pos"),
        (("grasp", "hands", 0, "quat"), [2.0, 0.0, 0.0, 0.0], "grasp.hands[0].quat"),
        (("arms", 1, "base_quat"), [1.0, 0.0, 0.0], "arms[1].base_quat"),
        (("grasp", "compliance", 0, "k_lin"), 1e999, "grasp.compliance[0].k_lin"),
        (("grasp", "compliance", 1, "d_lin"), -5.0, "grasp.compliance[1].d_lin"),
        (("grasp", "pad", "mass"), 1e999, "grasp.pad.mass"),
        (("grasp", "pad", "mass"), 1e308, "grasp.pad.mass"),  # object + pads overflows
        (
            ("arms", 0, "q_seed"),
            [1e308, 0.6, 0.0, -1.8, 0.0, 2.4, 0.8],
            "arms[0] (robot.xml): q_seed[0]",
        ),
        (("gravity",), [0.0, 0.0, 1e999], "gravity"),
        (("arms", 0, "file"), "pkg:robosuite/../robosuite/models/x.xml", "pkg: path"),
    ],
)
def test_the_scene_reader_is_as_strict_as_the_core_s(tmp_path, path, value, key):
    """Every number of a scene finite and in its range, every quaternion a unit one (a hand's
    was normalised silently), ``pkg:`` paths inside their package: a ModelError naming the
    file and the key, before any arm is read."""
    from dualarm.errors import DualArmError

    f = _write(tmp_path, _edit(path, value))
    f.write_text(f.read_text().replace("Infinity", "1e999"))  # JSON's own way to overflow
    with pytest.raises(DualArmError) as e:
        scene3d.load_scene(f)
    assert str(f) in str(e.value) or "pkg:" in str(e.value)
    assert key in str(e.value), str(e.value)


@pytest.mark.unit
def test_nan_and_infinity_are_not_json_in_a_scene(tmp_path):
    from dualarm.errors import InputError

    f = _write(tmp_path, _edit(("object", "mass"), float("nan")))
    with pytest.raises(InputError, match="NaN is not a JSON number"):
        scene3d.load_scene(f)


@pytest.mark.unit
def test_a_missing_arm_package_says_how_to_install_it_as_make_does():
    """From a wheel without robosuite, ``--suite all`` read only "no installed package
    'robosuite'": the message says the pin the Makefile installs (kept the same here)."""
    from dualarm.errors import ModelError

    make = (ROOT / "Makefile").read_text()
    pins = make.split("ARM_PACKAGES :=")[1].split("\n")[0].split()
    assert all(pin in pins for pin in scene3d.ARM_PACKAGES.values()), (pins, scene3d.ARM_PACKAGES)
    for pkg, pin in scene3d.ARM_PACKAGES.items():
        assert pin.split("==")[0] == pkg.replace("_", "-")
    scene3d.ARM_PACKAGES["nope_pkg"] = "nope-pkg==1.0"
    try:
        with pytest.raises(ModelError, match=r"pip install --no-deps nope-pkg==1\.0, as make does"):
            scene3d.resolve("pkg:nope_pkg/x.xml", ROOT)
    finally:
        del scene3d.ARM_PACKAGES["nope_pkg"]


def _stl(path, scale=0.05):
    """A binary STL of a tetrahedron (MuJoCo reads binary STL)."""
    import struct

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * scale
    faces = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]
    out = bytearray(80) + struct.pack("<I", len(faces))
    for f in faces:
        out += struct.pack("<3f", 0, 0, 0) + struct.pack("<9f", *v[list(f)].ravel())
        out += struct.pack("<H", 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(bytes(out))


_URDF = """<robot name="r"><link name="base"><inertial><mass value="1"/>
<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
<visual><geometry><mesh filename="package://mypkg/meshes/look.dae"/></geometry></visual>
<collision><geometry><mesh filename="package://mypkg/meshes/link.stl"/></geometry></collision>
<collision><geometry><mesh filename="package://elsewhere/x.stl"/></geometry></collision>
<collision><geometry><mesh filename="../meshes/link.stl"/></geometry></collision>
<collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision></link></robot>"""


@pytest.mark.unit
def test_a_urdf_s_package_meshes_are_found_as_ros_finds_them_and_the_rest_left_out(
    tmp_path, monkeypatch
):
    """docs/scenes.md: ``package://NAME/...`` in ``ROS_PACKAGE_PATH`` (a folder holding the
    package, one level down in a workspace's ``src``, or the package's own folder), then the
    scene's folder; a relative mesh from the URDF's folder; a mesh not found or in a format
    MuJoCo does not read (``.dae``) left out, each named with why."""
    from dualarm.spatial.arms import urdf_for_scene

    pkg = tmp_path / "ws" / "src" / "repo" / "mypkg"
    (pkg / "package.xml").parent.mkdir(parents=True)
    (pkg / "package.xml").write_text("<package><name>mypkg</name></package>")
    _stl(pkg / "meshes" / "link.stl")
    (pkg / "meshes" / "look.dae").write_text("<COLLADA/>")
    urdf = pkg / "urdf" / "arm.urdf"
    urdf.parent.mkdir()
    urdf.write_text(_URDF)
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    xml, left = urdf_for_scene(_URDF, urdf)
    assert sorted(left) == sorted([
        ("package://mypkg/meshes/look.dae", "not found"),
        ("package://mypkg/meshes/link.stl", "not found"),
        ("package://elsewhere/x.stl", "not found"),
    ])  # fmt: skip
    m = mujoco.MjSpec.from_string(xml).compile()
    assert m.nmesh == 1 and m.ngeom == 2  # the relative mesh and the box
    for where in (tmp_path / "ws" / "src", pkg, tmp_path / "ws" / "src" / "repo"):
        monkeypatch.setenv("ROS_PACKAGE_PATH", f"/nonexistent:{where}")
        xml, left = urdf_for_scene(_URDF, urdf)
        assert sorted(left) == [
            ("package://elsewhere/x.stl", "not found"),
            ("package://mypkg/meshes/look.dae", ".dae not read"),
        ], where
        m = mujoco.MjSpec.from_string(xml).compile()
        assert m.nmesh == 1 and m.ngeom == 3, where  # one file, two geoms
        assert str((pkg / "meshes" / "link.stl").resolve()) in xml
    # the dynamics' reading leaves every geometry out, found or not
    from dualarm.spatial.arms import urdf_for_dynamics

    assert mujoco.MjSpec.from_string(urdf_for_dynamics(_URDF, urdf)).compile().ngeom == 0


def _ur10():
    """example-robot-data 6.0.0's UR10 URDF as published, and its package's parent folder
    (what ROS_PACKAGE_PATH names); skipped with a message where it is not installed."""
    from importlib import metadata

    try:
        share = Path(metadata.distribution("example-robot-data").locate_file("cmeel.prefix/share"))
    except metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (make installs it: ARM_PACKAGES)")
    return share / "example-robot-data/robots/ur_description/urdf/ur10_robot.urdf", share


def _ur10_scene(tmp_path):
    import json

    urdf, share = _ur10()
    doc = json.loads((SCENES / "two_pandas_box_point.json").read_text())
    for arm, y, s in zip(doc["arms"], (-0.6, 0.6), (1, -1), strict=True):
        arm.update(file=str(urdf), hand="tool0", base_pos=[0.0, y, 0.0],
                   q_seed=[s * 1.2, -1.2, 1.6, -0.4, 1.57, 0.0])  # fmt: skip
    doc["object"]["pos"] = [0.6, 0.0, 0.45]
    (tmp_path / "ur10.json").write_text(json.dumps(doc))
    rac = json.loads((SCENES / "two_pandas_box_point_rac.json").read_text())
    rac.update(scene="ur10.json", duration=2.0)
    rac["trajectory"].update(start=0.2, end=0.8)
    rac["internal"]["ramp"] = 0.2
    (tmp_path / "ur10_rac.json").write_text(json.dumps(rac))
    return tmp_path / "ur10.json", tmp_path / "ur10_rac.json", share


@pytest.mark.e2e
def test_a_scene_of_urdfs_as_published_passes_and_draws_their_meshes_from_ros_package_path(
    tmp_path, monkeypatch
):
    """Issue: a scene naming example-robot-data's ur10_robot.urdf exited 2 with "Error opening
    file 'package:/example-robot-data/...'". Without ROS_PACKAGE_PATH its meshes are left out
    with a one-line note and every level passes; with it the scene's MuJoCo model (what the
    report's frames draw) carries the UR10's seven collision meshes (its .dae visuals: a
    format MuJoCo does not read)."""
    import subprocess
    import sys

    scene, rac, share = _ur10_scene(tmp_path)
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    argv = [sys.executable, "-m", "dualarm", "validate", "--quiet"]
    r = subprocess.run([*argv, "--scene", str(scene), "--out", "a"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr
    (note,) = [x for x in r.stderr.splitlines() if "meshes left out" in x]
    assert (
        "14 meshes left out of the scene's MuJoCo model (14 not found, e.g. package://example-robot-data/"
        in note
    ), note
    env = {**os.environ, "ROS_PACKAGE_PATH": str(share)}
    r = subprocess.run([*argv, "--scenario", str(rac), "--out", "b"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    assert "7 meshes left out of the scene's MuJoCo model (7 .dae not read" in r.stderr, r.stderr
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(share))
    m, _, _ = scene3d.mujoco_model(scene3d.load_scene(scene), 1e-3)
    assert m.nmesh == 14  # seven collision meshes per arm


@pytest.mark.unit
def test_an_arm_error_names_the_scene_the_arm_and_its_file(tmp_path):
    import json

    from dualarm.errors import ModelError

    doc = json.loads((SCENES / "two_pandas_box_point.json").read_text())
    doc["arms"][1]["file"] = "missing.urdf"
    f = tmp_path / "s.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(ModelError) as e:
        scene3d.load_scene(f)
    assert str(e.value).startswith(f"{f}: arms[1]: {tmp_path / 'missing.urdf'}: "), e.value
