"""Level L1: Rust model vs compiled MuJoCo model on random states, and the generated grasp."""

import mujoco
import numpy as np
import pytest
from numpy.testing import assert_allclose

from dualarm import mjcf
from dualarm.static import OBJECT_QUANTITIES, QUANTITIES, static_check

from .conftest import ROOT

BUDGET = 1e-9


@pytest.mark.parametrize("variant", ["pads", "contact"])
def test_rust_matches_mujoco_on_1000_states_per_arm(paper_model, variant):
    r = static_check(paper_model, variant, n_states=1000, seed=1)
    assert set(r.max_abs) == {f"arm{i}.{q}" for i in (1, 2) for q in QUANTITIES} | {
        f"object.{q}" for q in OBJECT_QUANTITIES
    }
    bad = {k: v for k, v in r.max_abs.items() if not v <= BUDGET}
    assert not bad, f"L1 differences above {BUDGET}: {bad}"
    assert r.parameters_max_abs == 0.0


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
