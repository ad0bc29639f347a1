"""The generated MuJoCo models: committed copies match the generator; names and settings."""

import mujoco
import pytest

from dualarm.errors import ModelError
from dualarm.reference import mjcf

from .conftest import ROOT


@pytest.mark.parametrize("variant", ["pads", "contact"])
def test_committed_mjcf_matches_generator(paper_model, variant):
    committed = (ROOT / "mjcf" / f"paper_{variant}.xml").read_text()
    assert committed == mjcf.build(paper_model, variant), (
        f"mjcf/paper_{variant}.xml drifted from the generator: run `make mjcf`"
    )


@pytest.mark.parametrize("variant", ["pads", "contact"])
def test_names_and_solver_settings(paper_model, variant):
    m = mujoco.MjModel.from_xml_string(mjcf.build(paper_model, variant))
    for i in (1, 2):
        for k in (1, 2, 3):
            assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f"arm{i}_j{k}") >= 0
            assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"arm{i}_m{k}") >= 0
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"arm{i}_tip") >= 0
    for name in ("object_x", "object_y", "object_th"):
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert m.opt.timestep == 0.001
    assert all(g == 1.0 for g in m.actuator_gear[:, 0])
    if variant == "pads":
        assert m.neq == 2
        assert list(m.eq_solref[0]) == [0.002, 1.0]
        assert list(m.eq_solimp[0]) == [0.9999, 0.9999, 0.001, 0.5, 2.0]


def test_pads_need_pad_mass(paper_model):
    import dualarm

    text = (
        (ROOT / "models" / "paper.json").read_text().replace('"pad_mass": 0.01', '"pad_mass": 0.0')
    )
    with pytest.raises(ModelError, match="pad_mass"):
        mjcf.build(dualarm.model_from_json(text, "nopad.json"), "pads")


def test_unknown_variant(paper_model):
    with pytest.raises(ModelError, match="unknown MJCF variant"):
        mjcf.build(paper_model, "springs")


def test_cli_writes_the_file(tmp_path, paper_model):
    from dualarm.cli import main

    out = tmp_path / "x.xml"
    assert main(["mjcf", str(ROOT / "models" / "paper.json"), "-o", str(out)]) == 0
    assert out.read_text() == mjcf.build(paper_model, "pads")
    assert main(["mjcf", str(tmp_path / "missing.json")]) == 2


def test_contact_variant_needs_fingers_on_the_faces():
    import dualarm

    text = (
        (ROOT / "models" / "paper.json")
        .read_text()
        .replace('"size": [0.2, 0.05]', '"size": [0.3, 0.05]')
    )
    model = dualarm.model_from_json(text, "wide.json")
    assert mjcf.build(model, "pads")  # the pads variant only draws the box
    with pytest.raises(ModelError, match="size\\[0\\] / 2 must equal half_length"):
        mjcf.build(model, "contact")
