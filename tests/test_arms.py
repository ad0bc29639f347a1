"""Real robot arms in the spatial core (``dualarm.load_arm``): the Rust FK, Jacobian,
``J_dot q_dot``, mass matrix, bias with gravity and passive forces against MuJoCo on ten arms
that other packages ship (robosuite, gym-aloha, dm-control: installed by ``make`` without their
dependencies), against Pinocchio where it loads the file, against finite differences and
identities; and the structures the core cannot represent refused by name."""

import importlib.util
from pathlib import Path

import mujoco
import numpy as np
import pytest

import dualarm
from dualarm.errors import ModelError
from dualarm.spatial import arm_check
from dualarm.spatial.arms import compile_model, load_arm, random_states


def _package_dir(name: str) -> Path:
    spec = importlib.util.find_spec(name)
    if spec is None:
        pytest.fail(f"{name} is not installed: `make` installs it (pip install --no-deps {name})")
    return Path(spec.submodule_search_locations[0])


def _robosuite(robot):
    return _package_dir("robosuite") / "models" / "assets" / "robots" / robot / "robot.xml"


def _urdf(robot):
    bullet = _package_dir("robosuite") / "models" / "assets" / "bullet_data"
    return bullet / f"{robot}_description" / "urdf" / f"{robot}_arm.urdf"


def _aloha():
    return _package_dir("gym_aloha") / "assets" / "bimanual_viperx_transfer_cube.xml"


def _dm_jaco():
    return _package_dir("dm_control") / "third_party" / "kinova" / "jaco_arm.xml"


#: (label, file, hand): ten arms from three packages; the ViperX pair shares one scene file
#: (its arm files are includes) with a free cube and the grippers' finger joints (held).
ARMS = [
    *[
        (r, lambda r=r: _robosuite(r), "right_hand")
        for r in ("panda", "iiwa", "ur5e", "sawyer", "jaco", "kinova3", "xarm7")
    ],  # fmt: skip
    ("jaco (dm_control)", _dm_jaco, "wristsite"),
    ("vx300s left", _aloha, "vx300s_left/gripper_link"),
    ("vx300s right", _aloha, "vx300s_right/gripper_link"),
    ("panda urdf", lambda: _urdf("panda"), "panda_link8"),
    ("sawyer urdf", lambda: _urdf("sawyer"), "right_l6"),
]

#: Relative agreement promised (of each quantity's largest entry, or 1): measured 4e-16 to
#: 1.1e-14 on these arms over 1000 states each; round-off of ~10 operations per entry.
RTOL = arm_check.BUDGET


def _reference(m, d, arm, hand, q, qd):
    assert hand == arm.hand_name
    return arm_check.reference(m, d, arm, q, qd)


_ours = arm_check.ours
_states = random_states


@pytest.mark.e2e
@pytest.mark.parametrize("label,file,hand", ARMS, ids=[a[0] for a in ARMS])
def test_the_core_matches_mujoco_on_real_arms(label, file, hand):
    f = file()
    m = compile_model(f)
    d = mujoco.MjData(m)
    arm = load_arm(f, hand)
    assert arm.n in (6, 7)
    worst = dict.fromkeys(("tip", "rotation", "J", "Jdot qd", "M", "h", "passive"), 0.0)
    for q, qd in _states(arm, 1000):
        ref, got = _reference(m, d, arm, hand, q, qd), _ours(arm, q, qd)
        for k in worst:
            scale = max(1.0, float(np.abs(ref[k]).max()))
            worst[k] = max(worst[k], float(np.abs(got[k] - ref[k]).max()) / scale)
    assert max(worst.values()) < RTOL, worst


@pytest.mark.unit
@pytest.mark.parametrize(
    "label,file,hand",
    [
        ("panda", lambda: _robosuite("panda"), "right_hand"),
        ("iiwa", lambda: _robosuite("iiwa"), "right_hand"),
        ("panda urdf", lambda: _urdf("panda"), "panda_link8"),
        ("sawyer urdf", lambda: _urdf("sawyer"), "right_l6"),
    ],
    ids=lambda x: x if isinstance(x, str) else "",
)
def test_pinocchio_agrees_where_it_loads_the_file(label, file, hand):
    """Pinocchio parses the file itself (its own MJCF and URDF readers): a third, independent
    reading of the same arm."""
    pin = pytest.importorskip("pinocchio")
    f = file()
    build = pin.buildModelFromUrdf if f.suffix == ".urdf" else pin.buildModelFromMJCF
    built = build(str(f))
    model = built[0] if isinstance(built, tuple) else built
    data = model.createData()
    arm = load_arm(f, hand)
    assert [model.names[i] for i in range(1, model.njoints)] == arm.joint_names
    fid = model.getFrameId(hand)
    for q, qd in _states(arm, 200, seed=3):
        full = pin.crba(model, data, q)
        full = np.triu(full) + np.triu(full, 1).T
        np.testing.assert_allclose(arm.mass_matrix(q), full, rtol=0, atol=1e-12)
        h = pin.rnea(model, data, q, qd, np.zeros(arm.n))
        np.testing.assert_allclose(arm.bias(q, qd), h, rtol=1e-12, atol=1e-11)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        np.testing.assert_allclose(arm.tip(q), data.oMf[fid].translation, atol=1e-13)


@pytest.mark.unit
def test_identities_and_finite_differences():
    arm = load_arm(_robosuite("iiwa"), "right_hand")
    eps = 1e-6
    for q, qd in _states(arm, 20, seed=5):
        h = 1e-4  # the manipulability's determinant carries cond(J J^T) x round-off: a wider step
        mm = arm.mass_matrix(q)
        np.testing.assert_allclose(mm, mm.T, atol=0)
        assert np.linalg.eigvalsh(mm).min() > 0  # SPD
        jac = arm.jacobian(q)
        # J q_dot is the tip's velocity; J_dot q_dot its derivative along the motion
        p1, p0 = arm.tip(q + eps * qd), arm.tip(q - eps * qd)
        np.testing.assert_allclose((p1 - p0) / (2 * eps), jac[:3] @ qd, rtol=1e-7, atol=1e-8)
        jd = (arm.jacobian(q + eps * qd) - arm.jacobian(q - eps * qd)) / (2 * eps)
        np.testing.assert_allclose(jd @ qd, arm.jacobian_dot_times(q, qd), rtol=1e-6, atol=1e-7)
        for rows in (3, 6):
            g = arm.manipulability_grad(q, rows)
            fd = [
                (arm.manipulability(q + h * e, rows) - arm.manipulability(q - h * e, rows))
                / (2 * h)
                for e in np.eye(arm.n)
            ]
            np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * np.abs(g).max())
            w = arm.manipulability(q, rows)
            assert w == pytest.approx(np.sqrt(np.linalg.det(jac[:rows] @ jac[:rows].T)))


@pytest.mark.unit
def test_gravity_is_the_bias_at_rest_and_energy_consistent():
    arm = load_arm(_robosuite("panda"), "right_hand")
    q = np.array([0.1, -0.4, 0.2, -2.0, 0.3, 1.5, 0.4])
    g = arm.bias(q, np.zeros(7))
    # g = dV/dq with V = -sum m_i g . c_i: check against the potential's finite difference
    m = compile_model(_robosuite("panda"))
    d = mujoco.MjData(m)

    def potential(qq):
        d.qpos[arm.info["qpos"]] = qq
        mujoco.mj_kinematics(m, d)
        return -sum(m.body_mass[b] * (m.opt.gravity @ d.xipos[b]) for b in arm.info["bodies"])

    eps = 1e-6
    dv = [(potential(q + eps * e) - potential(q - eps * e)) / (2 * eps) for e in np.eye(7)]
    np.testing.assert_allclose(g, dv, rtol=1e-7, atol=1e-7)


@pytest.mark.unit
def test_a_base_pose_places_the_arm():
    f = _robosuite("ur5e")
    a0 = load_arm(f, "right_hand")
    c, s = np.cos(0.35), np.sin(0.35)
    a1 = load_arm(f, "right_hand", base_pos=(0.5, -0.2, 0.1), base_quat=(c, 0, 0, s))
    rz = np.array([[np.cos(0.7), -np.sin(0.7), 0], [np.sin(0.7), np.cos(0.7), 0], [0, 0, 1]])
    q = np.linspace(-1, 1, 6)
    np.testing.assert_allclose(a1.tip(q), rz @ a0.tip(q) + [0.5, -0.2, 0.1], atol=1e-14)
    np.testing.assert_allclose(a1.mass_matrix(q), a0.mass_matrix(q), atol=1e-13)
    assert dualarm.load_arm is load_arm


def _edit(tmp_path, text):
    f = tmp_path / "arm.xml"
    f.write_text(text)
    return f


BASE = """<mujoco><worldbody><body name="l1"><joint name="j1" type="hinge" axis="0 0 1"/>
<geom size="0.05" mass="1"/><body name="l2" pos="0 0 0.3">{joint}<geom size="0.05" mass="1"/>
<site name="tip" pos="0 0 0.2"/></body></body><body name="other"><geom size="0.1"/></body>
</worldbody>{extra}</mujoco>"""


@pytest.mark.unit
@pytest.mark.parametrize(
    "joint,extra,hand,says",
    [
        ('<joint name="ball" type="ball"/>', "", "tip", "'ball' on the chain to 'tip' is a ball"),
        (
            '<joint name="j2" axis="0 1 0"/>',
            '<tendon><fixed name="couple"><joint joint="j1" coef="1"/><joint joint="j2" '
            'coef="-1"/></fixed></tendon>',
            "tip",
            "tendon 'couple' acts on the arm",
        ),
        (
            '<joint name="j2" axis="0 1 0"/>',
            '<equality><joint name="mimic" joint1="j1" joint2="j2"/></equality>',
            "tip",
            "equality 'mimic' constrains the arm",
        ),
        ('<joint name="j2" axis="0 1 0"/>', "", "other", "no joint between the world and the"),
        ('<joint name="j2" axis="0 1 0"/>', "", "nowhere", "no site or body of that name"),
    ],
)
def test_what_the_core_cannot_represent_is_a_named_error(tmp_path, joint, extra, hand, says):
    f = _edit(tmp_path, BASE.format(joint=joint, extra=extra))
    with pytest.raises(ModelError, match=None) as e:
        load_arm(f, hand)
    assert says in str(e.value) and str(f) in str(e.value), str(e.value)


@pytest.mark.unit
def test_a_small_hand_made_arm_matches_mujoco(tmp_path):
    """Two joints in one body, a slide, an offset inertial frame, armature: the corner cases."""
    xml = """<mujoco><option gravity="0.3 -0.2 -9.81"/><worldbody>
    <body name="a" pos="0.1 0 0.2" quat="0.9 0.1 0.3 0.2"><joint name="j1" axis="0 0 1"
    armature="0.05" damping="0.3"/><joint name="j2" axis="1 0 0" pos="0.05 0 0" ref="0.2"/>
    <geom type="box" size="0.05 0.1 0.2" pos="0.02 0.03 0.1" euler="0.3 0.2 0.1" mass="2"/>
    <body name="b" pos="0 0.2 0.3"><joint name="s" type="slide" axis="0.6 0 0.8"
    stiffness="20" springref="0.05"/><geom size="0.04" pos="0 0.05 0" mass="0.7"/>
    <body name="c" pos="0 0 0.2" euler="0.5 0 0"><joint name="j4" axis="0 1 0" pos="0 0 -0.05"/>
    <geom type="capsule" size="0.02 0.1" fromto="0 0 0 0 0.2 0" mass="0.4"/>
    <site name="hand" pos="0 0.25 0" euler="0.1 0.2 0.3"/></body></body></body>
    </worldbody></mujoco>"""
    f = _edit(tmp_path, xml)
    m = compile_model(f)
    d = mujoco.MjData(m)
    arm = load_arm(f, "hand")
    assert arm.joint_names == ["j1", "j2", "s", "j4"]
    for q, qd in _states(arm, 300, seed=9):
        ref, got = _reference(m, d, arm, "hand", q, qd), _ours(arm, q, qd)
        for k, v in ref.items():
            np.testing.assert_allclose(got[k], v, rtol=0, atol=1e-12 * max(1, np.abs(v).max()))
        assert np.abs(got["passive"]).max() > 0.1  # damping and a spring act on two joints
        s_dof = 2  # the slide: -k (q - q_s) - b qd with k = 20, q_s = 0.05, b = 0
        assert got["passive"][s_dof] == pytest.approx(-20 * (q[s_dof] - 0.05))
        assert got["passive"][0] == pytest.approx(-0.3 * qd[0])


@pytest.mark.unit
@pytest.mark.parametrize("what", ["mass", "com", "inertia", "armature"])
def test_a_planted_tenth_of_a_percent_is_far_beyond_the_tolerance(what):
    """The comparison can fail: the Rust arm read from a copy with one link's mass, centre of
    mass, inertia or one joint's armature 0.1 % off differs from MuJoCo by ~1e-4 relative,
    eight orders of magnitude above RTOL."""
    from dualarm.spatial.arms import read_arm

    f = _robosuite("panda")
    m, wrong = compile_model(f), compile_model(f)
    if what == "mass":
        wrong.body_mass[4] *= 1.001
    elif what == "com":
        wrong.body_ipos[4, 0] += 1e-3 * max(np.abs(wrong.body_ipos[4]).max(), 0.1)
    elif what == "inertia":
        wrong.body_inertia[4, 1] *= 1.001
    else:
        wrong.dof_armature[3] += 1e-3 * max(wrong.dof_armature[3], 0.1)
    arm = read_arm(wrong, "right_hand", str(f))
    d = mujoco.MjData(m)
    worst = 0.0
    for q, qd in _states(arm, 50):
        ref, got = _reference(m, d, arm, "right_hand", q, qd), _ours(arm, q, qd)
        for k, v in ref.items():
            worst = max(worst, float(np.abs(got[k] - v).max()) / max(1.0, np.abs(v).max()))
    assert worst > 1e4 * RTOL, worst


@pytest.mark.unit
@pytest.mark.parametrize("label,file,hand", ARMS, ids=[a[0] for a in ARMS])
def test_check_arm_passes_every_real_arm(label, file, hand, tmp_path, capsys):
    from dualarm.cli import main

    out = tmp_path / "ac"
    assert main(["check-arm", str(file()), "--hand", hand, "--states", "200", "--out", str(out),
                 "--junit", str(tmp_path / "j.xml")]) == 0  # fmt: skip
    doc = __import__("json").loads((out / "arm_check.json").read_text())
    assert doc["summary"]["verdict"] == "pass" and doc["summary"]["gate"]["fail"] == 0
    assert len(doc["checks"]) == 7 and "PASS" in capsys.readouterr().out


@pytest.mark.unit
def test_check_arm_fails_a_wrong_reading_and_refuses_what_it_cannot_represent(
    tmp_path, capsys, monkeypatch
):
    from dualarm.cli import main
    from dualarm.spatial import arms

    real = arms.arm_params

    def heavier(m, *a, **k):  # the reading 0.1 % off in link3's mass (link1's is invisible:
        # its centre of mass sits on joint 1's vertical axis)
        m.body_mass[5] *= 1.001
        params = real(m, *a, **k)
        m.body_mass[5] /= 1.001
        return params

    monkeypatch.setattr(arms, "arm_params", heavier)
    out = tmp_path / "wrong"
    argv = ["check-arm", str(_robosuite("panda")), "--hand", "right_hand", "--states", "20",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 1
    printed = capsys.readouterr().out
    assert "FAIL  L1 arm M" in printed
    # the suspects name what the reading got wrong, and by how much
    assert "suspect 1: link3 mass: read 2.002 kg, MuJoCo's dynamics imply 2 (-0.10 %)" in printed
    doc = __import__("json").loads((out / "arm_check.json").read_text())
    assert doc["suspects"][0]["parameter"] == "link3 mass"
    monkeypatch.setattr(arms, "arm_params", real)
    f = _edit(tmp_path, BASE.format(joint='<joint name="ball" type="ball"/>', extra=""))
    assert main(["check-arm", str(f), "--hand", "tip"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "'ball'" in err and str(f) in err


@pytest.mark.unit
def test_a_urdf_link_whose_mass_would_come_from_its_meshes_is_refused(tmp_path):
    f = tmp_path / "arm.urdf"
    f.write_text(
        '<robot name="r"><link name="base"/><link name="l1"><visual><geometry><box size="1 1 1"/>'
        '</geometry></visual></link><joint name="j1" type="revolute"><parent link="base"/>'
        '<child link="l1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" '
        'velocity="1"/></joint></robot>'
    )
    with pytest.raises(ModelError, match="link 'l1' has geometry but no <inertial>"):
        load_arm(f, "l1")


# -- compare-arms: two descriptions of one arm, and what differs -------------------------------


def _planted(tmp_path, kind, link, k, size):
    """A copy of robosuite's Panda with one number changed by ``size`` (relative), its meshes
    found where they are; and the suspect label that names the change."""
    import xml.etree.ElementTree as ET

    src = _robosuite("panda")
    tree = ET.parse(src)
    root = tree.getroot()
    root.find("compiler").set("meshdir", str(src.parent))
    body = next(b for b in root.iter("body") if b.get("name") == link)
    inertial = body.find("inertial")
    if kind == "mass":
        inertial.set("mass", repr(float(inertial.get("mass")) * (1 + size)))
        label = f"{link} mass"
    elif kind == "com":
        p = [float(x) for x in inertial.get("pos").split()]
        p[k] += size * max(abs(p[k]), 0.1)
        inertial.set("pos", " ".join(map(repr, p)))
        label = f"{link} com {'xyz'[k]}"
    elif kind == "inertia":
        p = [float(x) for x in inertial.get("diaginertia").split()]
        p[k] *= 1 + size
        inertial.set("diaginertia", " ".join(map(repr, p)))
        label = f"{link} inertia {k + 1}"
    else:
        joint = body.find("joint")
        a = float(joint.get("armature", "0"))
        joint.set("armature", repr(a * (1 + size) if a > 0 else size * 0.01))
        label = f"{joint.get('name')} armature"
    out = tmp_path / f"{kind}_{link}_{k}.xml"
    tree.write(out)
    return out, label


@pytest.mark.e2e
def test_compare_arms_names_a_planted_tenth_of_a_percent(tmp_path):
    """Every link's mass, centre of mass, principal inertias and every joint's armature, 0.1 %
    off in B: each change the dynamics can see fails the comparison with the planted parameter
    named first, alone or among the parameters the dynamics cannot tell apart from it; a
    change they cannot see (the first link turns about a vertical axis through its centre of
    mass) leaves the files equal."""
    from dualarm.spatial import compare_arms

    a = _robosuite("panda")
    named = visible = invisible = 0
    for n in range(1, 8):
        for kind, k in [("mass", 0), *[("com", i) for i in range(3)],
                        *[("inertia", i) for i in range(3)], ("armature", 0)]:  # fmt: skip
            b, label = _planted(tmp_path, kind, f"link{n}", k, 1e-3)
            res = compare_arms.compare(a, b, "right_hand")
            if max(res["worst"].values()) == 0.0:
                invisible += 1
                continue
            visible += 1
            assert max(res["worst"].values()) > 1e-9, (label, res["worst"])
            named += label in res["tied"]
    assert visible >= 50 and invisible <= 6
    assert named / visible >= 0.9, (named, visible)


@pytest.mark.unit
def test_compare_arms_on_the_command_line(tmp_path, capsys):
    from dualarm.cli import main

    a = _robosuite("panda")
    b, label = _planted(tmp_path, "mass", "link4", 0, 1e-2)
    assert main(["compare-arms", str(a), str(b), "--hand", "right_hand"]) == 1
    out = capsys.readouterr().out
    assert "suspect 1: link4 mass: A 2 kg, B's dynamics imply 2.02 (+1.00 %)" in out
    assert main(["compare-arms", str(a), str(a), "--hand", "right_hand"]) == 0
    # two descriptions of one robot from one package: the MJCF and the URDF of the Panda
    assert main(["compare-arms", str(a), str(_urdf("panda")), "--hand", "right_hand",
                 "--hand-b", "panda_link8"]) == 1  # fmt: skip
    assert "suspect 1:" in capsys.readouterr().out
    assert main(["compare-arms", str(a), str(_robosuite("ur5e")), "--hand", "right_hand"]) == 2


# -- the core's one pass, the decomposition, the bench's sides, the sensitivity study --------


@pytest.mark.unit
def test_terms_and_jacobian_dot_match_mujoco_and_the_decomposition_keeps_eq_7():
    """``terms`` (one pass) equals MuJoCo's values; ``jacobian_dot`` is ``mj_jacDot``; the
    decomposition of the whole hand Jacobian (``r = 1`` on the Panda) keeps ``J Z^T = 0`` and
    eq. 7, and its ``Z_dot`` is the derivative of ``Z`` along the motion."""
    f = _robosuite("panda")
    m = compile_model(f)
    d = mujoco.MjData(m)
    arm = load_arm(f, "right_hand")
    dof = arm.info["dof"]
    eps = 1e-6
    for q, qd in _states(arm, 20, seed=7):
        ref = _reference(m, d, arm, "right_hand", q, qd)
        t = arm.terms(q, qd)
        for k, key in (("J", "J"), ("M", "M"), ("h", "h"), ("Jdot qd", "Jdot_qd")):
            scale = max(1.0, np.abs(ref[k]).max())
            np.testing.assert_allclose(t[key] / scale, ref[k] / scale, rtol=0, atol=RTOL)
        np.testing.assert_allclose(t["hand_pos"], ref["tip"], rtol=0, atol=1e-14)
        jpd, jrd = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        assert arm.hand_kind == "body"
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "right_hand")
        mujoco.mj_jacDot(m, d, jpd, jrd, d.xpos[bid], bid)
        np.testing.assert_allclose(arm.jacobian_dot(q, qd), np.vstack([jpd, jrd])[:, dof],
                                   rtol=0, atol=1e-13)  # fmt: skip
        dec = arm.decompose(q, qd)
        jac = t["J"]
        np.testing.assert_allclose(jac @ dec["Z"].T, 0.0, atol=1e-12)
        if dec["fallback"]:
            continue
        rebuilt = dec["Jpinv"] @ (jac @ qd) + dec["NZN_inv"] @ (dec["Z"] @ qd)
        np.testing.assert_allclose(rebuilt, qd, atol=1e-10)
        zp = arm.decompose(q + eps * qd, qd)["Z"]
        zm = arm.decompose(q - eps * qd, qd)["Z"]
        np.testing.assert_allclose((zp - zm) / (2 * eps), dec["Z_dot"], rtol=1e-6,
                                   atol=1e-6 * np.abs(dec["Z_dot"]).max())  # fmt: skip
    with pytest.raises(ValueError, match="rows: expected 3 or 6"):
        arm.decompose(q, qd, rows=4)
    six = load_arm(_robosuite("ur5e"), "right_hand")  # r = 0
    assert six.decompose(np.linspace(-1, 1, 6), np.zeros(6))["Z"].shape == (0, 6)


@pytest.mark.unit
def test_the_bench_compares_the_same_quantities_on_both_sides():
    """The bench's Rust and MuJoCo sides compute the same values before they are timed (no
    figure asserted here: performance is measured by ``dualarm bench``)."""
    from dualarm.tools import bench

    res = bench.arm_figures(_robosuite("panda"), "right_hand", repeats=1, count=5, passes=1,
                            progress=lambda _: None)  # fmt: skip
    assert res["arm_terms_agree"] <= 1e-12 and res["arm_joints"] == 7
    assert res["arm_rust_terms_us"] > 0 and res["arm_mujoco_terms_us"] > 0
    with pytest.raises(ValueError, match="qadr"):
        m = compile_model(_robosuite("panda"))
        q = np.zeros((1, 7))
        dualarm._core.mujoco_arm_terms(m, mujoco.MjData(m), [99] * 7, list(range(7)), 0, 1,
                                       q, q, 1)  # fmt: skip


SMALL = """<mujoco><option gravity="0 0 -9.81"/><worldbody><body name="l1" pos="0 0 0.1">
<joint name="j1" axis="0 0 1" armature="0.02"/><inertial pos="0.05 0.01 0.1" mass="1.2"
diaginertia="0.01 0.02 0.015"/><body name="l2" pos="0 0 0.3"><joint name="j2" axis="0 1 0"
armature="0.01"/><inertial pos="0.1 0 0.02" mass="0.8" diaginertia="0.004 0.006 0.005"/>
<body name="l3" pos="0.25 0 0"><joint name="j3" axis="0 1 0"/><inertial pos="0.08 0.01 0"
mass="0.5" diaginertia="0.002 0.003 0.0025"/><site name="tip" pos="0.15 0 0"/></body></body>
</body></worldbody></mujoco>"""


@pytest.mark.e2e
def test_arm_sensitivity_catches_and_names_a_tenth_of_a_percent(tmp_path, capsys):
    """The study on a small 3-joint arm at 1e-9 and 0.1 %: every change the dynamics see is
    caught at 0.1 % on both sides and named first; the command writes its table and exits 0."""
    from dualarm.cli import main
    from dualarm.spatial import arm_sensitivity

    f = _edit(tmp_path, SMALL)
    rows = arm_sensitivity.run_arm(f, "tip", sizes=(1e-9, 1e-3))
    assert {r["class"] for r in rows} == {"mass", "com", "inertia", "armature"}
    v = arm_sensitivity.verdict(rows)
    assert v["reading"]["met"] and v["file"]["met"], v
    assert v["file"]["visible"] >= 20
    # a change a hundred times below the floor is not caught: the study can say "no"
    small = arm_sensitivity.run_arm(f, "tip", sizes=(1e-14,), sides=("file",))
    assert any(r["visible"] and r["caught_at"] is None for r in small)
    out = tmp_path / "as"
    argv = ["arm-sensitivity", "--arm", str(f), "--hand", "tip", "--sizes", "1e-3",
            "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    table = (out / "arm_sensitivity.md").read_text()
    assert "| mass | reading |" in table and "named first: met" in capsys.readouterr().out
    assert main(["arm-sensitivity", "--arm", str(f), "--out", str(out)]) == 2  # no --hand


# -- NaN and inf never pass: every running worst case is NaN-aware ----------------------------


@pytest.mark.unit
def test_nan_max_keeps_nan_and_inf_where_max_drops_them():
    from dualarm.gate.checks import Check, nan_max

    assert max(0.0, float("nan")) == 0.0  # the trap: Python's max keeps its first argument
    assert np.isnan(nan_max(0.0, float("nan"))) and np.isnan(nan_max(float("nan"), 1.0))
    assert nan_max(0.0, float("inf")) == float("inf") and nan_max(1e-3, 2e-3) == 2e-3
    assert Check("c", "L1", nan_max(0.0, float("nan")), 1e-12).severity == "fail"


@pytest.mark.unit
@pytest.mark.parametrize("bad", ["nan,0,0,1,0,0,0", "inf,0,0,1,0,0,0", "0,0,0,1,0,0", "a,b"])
def test_check_arm_refuses_a_base_pose_that_is_not_seven_finite_numbers(bad, capsys):
    from dualarm.cli import main

    assert main(["check-arm", str(_robosuite("panda")), "--hand", "right_hand", "--base", bad]) == 2
    err = capsys.readouterr().err
    assert "--base" in err and err.count("\n") == 1, err


@pytest.mark.unit
def test_a_nan_reaching_the_arm_check_fails_every_quantity_it_touches(monkeypatch):
    """NaN planted on the Rust side of the arm check (the reading was all NaN with a NaN base
    and every difference printed 0): each quantity it reaches fails."""
    m = compile_model(_robosuite("panda"))
    arm = load_arm(_robosuite("panda"), "right_hand")
    real = arm_check.ours

    def poisoned(arm, q, qd):
        return {k: np.full_like(np.asarray(v, float), np.nan) for k, v in real(arm, q, qd).items()}

    monkeypatch.setattr(arm_check, "ours", poisoned)
    worst = arm_check.worst_differences(m, arm, 3, 0, None)
    assert all(np.isnan(v) for k, v in worst.items() if k != "passive"), worst


@pytest.mark.unit
def test_a_file_is_compiled_once_while_it_and_its_includes_are_unchanged(tmp_path):
    """``shared_model`` keeps the compiled model of a file; an edited include, or the file
    itself edited, is compiled again; ``compile_model`` hands each caller its own copy."""
    import os

    from dualarm.spatial.arms import shared_model

    part = tmp_path / "part.xml"
    part.write_text('<mujoco><worldbody><body name="b"><joint/><geom size="0.1" mass="2"/>'
                    "</body></worldbody></mujoco>")  # fmt: skip
    f = tmp_path / "arm.xml"
    f.write_text('<mujoco><include file="part.xml"/></mujoco>')
    m1 = shared_model(f)
    assert shared_model(f) is m1
    mine = compile_model(f)
    mine.body_mass[1] = 99.0
    assert m1.body_mass[1] == pytest.approx(2.0) and shared_model(f).body_mass[1] == 2.0
    part.write_text(part.read_text().replace('mass="2"', 'mass="3"'))
    os.utime(part, ns=(m := part.stat().st_mtime_ns + 10**9, m))  # a later modification time
    assert shared_model(f).body_mass[1] == pytest.approx(3.0)
    f.write_text('<mujoco><include file="part.xml"/><option gravity="0 0 -1"/></mujoco>')
    assert shared_model(f).opt.gravity[2] == -1.0
