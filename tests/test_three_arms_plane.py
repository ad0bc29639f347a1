"""Three arms in the plane: the paper's pair at the end faces and a third arm from below
(``models/paper_three*.json``). The loader's rules for ``object.contacts``; the object's grasp
matrix, linkage basis and contact Jacobian for three contacts (``W B = 0``, ``J_o = W^T``, each
member a compression along its line); the four shipped scenarios pass every level (the Rust
plant and MuJoCo's pads, arm for arm); a 0.1 % error planted in the third arm's MuJoCo link
fails and is named; the contact variant is refused (two fingers on the end faces)."""

import json

import numpy as np
import pytest

import dualarm
from dualarm.errors import ModelError
from dualarm.reference import mjcf

from .conftest import MODELS

THREE = [f"{m}_{c}" for m in ("paper_three", "paper_rigid_three") for c in ("rac", "impedance")]


def _model_doc() -> dict:
    return json.loads((MODELS / "paper_three.json").read_text())


def _refused(doc: dict, *needles: str) -> None:
    with pytest.raises(Exception) as e:
        dualarm.model_from_json(json.dumps(doc), "three.json")
    msg = str(e.value)
    for n in needles:
        assert n in msg, msg


@pytest.mark.unit
def test_contacts_are_required_checked_and_named():
    doc = _model_doc()
    del doc["object"]["contacts"]
    _refused(doc, "three.json", "object.contacts", "3 arms")
    doc = _model_doc()
    doc["object"]["contacts"] = doc["object"]["contacts"][:2]
    _refused(doc, "object.contacts", "one site per arm (3), got 2")
    doc = _model_doc()
    doc["object"]["contacts"][2]["normal"] = [0.0, 2.0]
    _refused(doc, "object.contacts[2].normal", "unit vector")
    doc = _model_doc()
    doc["object"]["contacts"][2]["at"] = [-0.1, 0.0]
    _refused(doc, "object.contacts", "hands 1 and 3 hold the object at one point")
    doc = _model_doc()
    doc["object"]["contacts"][2]["where"] = 1
    _refused(doc, "object.contacts[2]", "where")
    doc = _model_doc()
    doc["grasp"]["elbow"] = [1, -1]
    _refused(doc, "grasp.elbow", "expected 3 numbers")
    doc = _model_doc()
    doc["arms"] = doc["arms"] * 3
    _refused(doc, "arms", "2..=8 arms, got 9")


@pytest.mark.unit
def test_a_pulling_setpoint_is_refused_by_contact():
    doc = json.loads((MODELS / "paper_three_rac.json").read_text())
    doc["model"] = str(MODELS / "paper_three.json")
    doc["force"]["V_Id"] = [10.0, -1.0, -1.0]  # the members to the third arm in tension
    with pytest.raises(Exception) as e:
        dualarm.scenario_from_json(json.dumps(doc), "three_rac.json", MODELS)
    assert "force.V_Id" in str(e.value) and "pulls at contact 3" in str(e.value), str(e.value)


@pytest.mark.unit
@pytest.mark.parametrize("name", ["paper_three.json", "paper_rigid_three.json"])
def test_the_linkage_basis_is_the_null_space_of_w(name):
    m = dualarm.load_model(MODELS / name)
    obj = m.object
    rows = 3 * obj.task_dim
    assert obj.hands == 3 and obj.n_internal == rows - 3
    names = obj.internal_names
    assert names[:3] == ["compression 1-2", "compression 1-3", "compression 2-3"]
    if obj.rigid:
        assert names[3:] == ["shear 1-2", "bending 1-2", "bending 1-3"]
    rng = np.random.default_rng(0)
    for theta in rng.uniform(-np.pi, np.pi, 5):
        w, b = obj.grasp_matrix(theta), obj.internal_basis(theta)
        assert w.shape == (3, rows) and b.shape == (rows, rows - 3)
        np.testing.assert_allclose(w @ b, 0.0, atol=1e-14)
        assert np.linalg.matrix_rank(b) == rows - 3
        np.testing.assert_allclose(obj.contact_jacobian(theta), w.T, atol=1e-15)
        # compression 1-3 pushes hand 1 toward hand 3 and hand 3 toward hand 1
        p = obj.contact_points([0.0, 0.0, theta])
        e13 = (p[2] - p[0]) / np.linalg.norm(p[2] - p[0])
        k = obj.task_dim
        np.testing.assert_allclose(b[0:2, 1], e13, atol=1e-14)
        np.testing.assert_allclose(b[2 * k : 2 * k + 2, 1], -e13, atol=1e-14)
    # each contact's normal points into the object at its site
    nu = obj.contact_normals(0.0)
    for (at, normal), n in zip(obj.sites, nu, strict=True):
        np.testing.assert_allclose(n, normal, atol=1e-15)
        assert np.dot(at, normal) < 0.0


@pytest.mark.unit
def test_the_contact_variant_is_refused_and_the_pads_hold_three():
    m = dualarm.load_model(MODELS / "paper_three.json")
    assert not mjcf.contact_variant_applies(m)
    with pytest.raises(ModelError, match="3 arms: the contact variant"):
        mjcf.build(m, "contact")
    text = mjcf.build(m, "pads")
    assert text.count('<body name="pad') == 3 and 'name="arm3_tip"' in text


@pytest.mark.e2e
@pytest.mark.parametrize("name", THREE)
def test_three_arm_scenarios_pass_every_level(name):
    from dualarm import suite

    s = dualarm.load_scenario(MODELS / f"{name}.json")
    res = suite.run_suite([s], ["pads", "contact"], 1.0)
    bad = [(c.name, c.value, c.budget) for c in res.checks if c.gate and c.severity != "pass"]
    assert not bad, bad
    names = {c.name for c in res.checks}
    # every arm compared, every internal component claimed; no contact variant for three arms
    assert {"L1 pads arm3.M", "L3 pads torques", "L4 rust V_I within 1%"} <= names, sorted(names)
    assert not any("contact" in n for n in names), sorted(n for n in names if "contact" in n)
    assert {f"{name}_rust", f"{name}_mujoco-pads"} == set(res.traces)
    assert res.traces[f"{name}_rust"]["delta"].shape[1] == 3


@pytest.mark.e2e
def test_a_third_arm_error_in_mujoco_fails_and_is_named():
    # the MuJoCo side's third arm 0.1 % heavier in its first link than the Rust model's
    from dualarm import suite

    s = dualarm.load_scenario(MODELS / "paper_three_rac.json")
    wrong = s.model.with_value(("arms", 2, "masses", 0), 20.0 * 1.001, "planted.json")
    res = suite.run_suite([s], ["pads"], 1.0, mujoco_model=wrong)
    failing = {c.name: c for c in res.checks if c.gating_failure}
    assert "L1 pads compiled parameters" in failing or "L1 pads arm3.M" in failing, sorted(failing)
    l1 = next(c for c in res.checks if c.name.startswith("L1 pads") and c.suspects)
    assert l1.suspects[0]["parameter"] == "arm 3 link 1 mass", l1.suspects[:2]
    assert any(n.startswith("L2") for n in failing), sorted(failing)


@pytest.mark.unit
def test_the_stiff_rerun_quarters_both_parts_of_the_connects_softness():
    # MuJoCo's constraint force solves (A + R) f = a_ref - a_0, R = (1 - d) / d * diagApprox
    # with d clamped at 0.9999 whatever solimp says: the stiff rerun halves the solref time
    # constant (the spring 4x stiffer) and quarters R (the regularisation), nothing else
    from dualarm.reference.mujoco_plant import MujocoPlant

    s = dualarm.load_scenario(MODELS / "paper_three_impedance.json")
    nominal, stiff = (MujocoPlant(s, "pads", substeps=16, connect_scale=f) for f in (1.0, 0.5))
    rows = nominal.reader.eq_rows
    assert len(rows) == 9  # three connects, three rows each
    np.testing.assert_allclose(stiff.d.efc_R[rows], nominal.d.efc_R[rows] / 4, rtol=1e-12)
    grips = list(nominal.el.grips)
    np.testing.assert_array_equal(stiff.m.eq_solref[grips, 0], nominal.m.eq_solref[grips, 0] / 2)
    np.testing.assert_array_equal(stiff.m.body_mass, nominal.m.body_mass)
    # the pinned force at rest moves toward the hard constraint's (the Rust plant's)
    rust = dualarm.RustPlant(s)
    f_rust, f_nom, f_stiff = rust.state()["F"], nominal.forces(), stiff.forces()
    e_nom, e_stiff = np.abs(f_nom - f_rust).max(), np.abs(f_stiff - f_rust).max()
    assert 3.5 < e_nom / e_stiff < 4.5, (e_nom, e_stiff)


@pytest.mark.e2e
def test_the_floor_accounts_for_the_whole_point_impedance_difference():
    # Against MuJoCo made nearly exact (64 substeps, connect time constant / 8, regularisation
    # / 64) the Rust plant agrees to about 1 % of its difference from the nominal reference:
    # that difference is the reference's soft connect, and the floor's soft-connect term
    # (4/3 of the stiff rerun's change) must cover it; with the time constant alone halved it
    # came to 0.37 of it and the object angle warned on 25 of 50 sweep samples
    from dualarm.gate.floor import RICHARDSON, Signal, max_diff
    from dualarm.reference.mujoco_plant import run_mujoco

    s = dualarm.load_scenario(MODELS / "paper_three_impedance.json")
    rust = dualarm.simulate(s)
    nom, half, stiff, exact = (
        run_mujoco(s, "pads", substeps=sub, connect_scale=f)
        for sub, f in ((8, 1.0), (16, 1.0), (16, 0.5), (64, 0.125))
    )
    for sig in (Signal("object angle", "phi", slice(2, 3), "rad"),
                Signal("object position", "phi", slice(0, 2), "m")):  # fmt: skip
        diff, soft = max_diff(rust, nom, sig), max_diff(nom, exact, sig)
        assert max_diff(rust, exact, sig) < 0.03 * diff, (sig.label, diff)
        term = RICHARDSON * max_diff(half, stiff, sig)
        assert 1.0 <= term / soft < 1.4, (sig.label, term, soft)
