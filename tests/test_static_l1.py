"""Level L1: Rust model vs compiled MuJoCo model on random states, and the generated grasp."""

import json

import mujoco
import numpy as np
import pytest
from numpy.testing import assert_allclose

import dualarm
from dualarm import suite
from dualarm.levels.static import OBJECT_QUANTITIES, QUANTITIES, static_check
from dualarm.reference import mjcf

from .conftest import ROOT

pytestmark = pytest.mark.unit

BUDGET = 1e-9


@pytest.mark.parametrize("variant", ["pads", "contact"])
def test_rust_matches_mujoco_on_1000_states_per_arm(paper_model, variant):
    r = static_check(paper_model, variant, n_states=1000, seed=1)
    pads = {"pads.points", "pads.spring", "pads.mass"} if variant == "pads" else set()
    assert (
        set(r.max_abs)
        == {f"arm{i}.{q}" for i in (1, 2) for q in QUANTITIES}
        | {f"object.{q}" for q in OBJECT_QUANTITIES}
        | {"object.M", "object.size"}
        | pads
    )
    tol = suite.load_tolerances()["L1"]
    bad = {k: v for k, v in r.max_abs.items() if not v <= tol[k.split(".")[1]]}
    assert not bad, f"L1 differences above their budgets: {bad}"
    assert r.parameters_max_abs == 0.0
    assert r.suspects == []


# (where in the model file, factor, the L1 quantity that must catch it)
PLANTED = [
    (("contact", "K_stiff"), 1.001, "pads.spring"),
    (("contact", "D_stiff"), 1.001, "pads.spring"),
    (("contact", "pad_mass"), 1.001, "pads.mass"),
    (("object", "half_length"), 1.001, "pads.points"),
    (("object", "mass"), 1.001, "object.M"),
    (("object", "size"), 1.001, "object.size"),
    (("arms", "base"), 1.001, "arm1.tip"),
]


@pytest.mark.parametrize("where,factor,catches", PLANTED)
def test_l1_catches_a_planted_error_in_the_mjcf(paper_model, tmp_path, where, factor, catches):
    """Every number of the model file is seen by what the compiled MJCF does: an MJCF
    generated from a model with one number 0.1% off fails the L1 quantity named, by orders of
    magnitude above its budget, against the true model."""
    doc = json.loads((ROOT / "models" / "paper.json").read_text())
    sec, key = where
    if sec == "arms":
        doc["arms"][0][key] = [x * factor + 1e-3 for x in doc["arms"][0][key]]
    elif isinstance(doc[sec][key], list):
        doc[sec][key] = [x * factor for x in doc[sec][key]]
    else:
        doc[sec][key] *= factor
    if (sec, key) == ("object", "half_length"):
        doc["object"]["size"][0] *= factor  # keep the box consistent with the pads
    wrong = dualarm.model_from_json(json.dumps(doc), "wrong.json")
    xml = tmp_path / "wrong.xml"
    xml.write_text(mjcf.build(wrong, "pads"))
    r = static_check(paper_model, "pads", n_states=50, seed=2, mjcf_file=xml)
    budget = suite.load_tolerances()["L1"][catches.split(".")[1]]
    assert r.max_abs[catches] > 1e3 * budget, r.max_abs


def test_static_check_catches_a_wrong_mass(paper_model):
    """The check is not blind: a model with one link 1% heavier than the MJCF fails it."""
    text = (ROOT / "models" / "paper.json").read_text()
    wrong = dualarm_model_from(text.replace("[20.0, 10.0, 10.0]", "[20.2, 10.0, 10.0]", 1))
    m = mujoco.MjModel.from_xml_string(mjcf.build(paper_model, "pads"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    q = d.qpos[:3]
    assert np.max(np.abs(full[:3, :3] - wrong.arms[0].mass_matrix(q))) > 1e-3


def dualarm_model_from(text):
    import dualarm

    return dualarm.model_from_json(text, "wrong.json")


def test_initial_grasp_satisfies_connects_and_squeezes_pads(paper_model):
    m = mujoco.MjModel.from_xml_string(mjcf.build(paper_model, "pads"))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    eq_rows = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    assert eq_rows.sum() == 6  # two connects, three rows each
    assert_allclose(d.efc_pos[eq_rows], 0.0, atol=1e-12)
    k = paper_model.contact["K_stiff"]
    delta0 = paper_model.grasp["delta_0"]
    for i in (1, 2):
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"pad{i}_slide")
        assert_allclose(d.qfrc_spring[m.jnt_dofadr[j]], -k * delta0, rtol=1e-12)
    assert_allclose(k * delta0, 5.0, rtol=1e-12)


def test_keyframe_matches_rust_ik(paper_model):
    q1, q2, phi = paper_model.initial_grasp()
    m = mujoco.MjModel.from_xml_string(mjcf.build(paper_model, "pads"))
    assert_allclose(m.key_qpos[0][:9], np.concatenate([q1, q2, phi]), atol=0)
    pts = paper_model.object.contact_points(phi, paper_model.grasp["delta_0"])
    for i, q in enumerate((q1, q2)):
        assert_allclose(paper_model.arms[i].tip(q)[:2], pts[i], atol=1e-14)
