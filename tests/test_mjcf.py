"""The generated MuJoCo models: committed copies match the generator; names and settings."""

import mujoco
import numpy as np
import pytest

import dualarm
from dualarm.errors import ModelError
from dualarm.reference import mjcf

from .conftest import ROOT

pytestmark = pytest.mark.unit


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


def _arrays(m):
    """Every numeric array of a compiled model, by name."""
    out = {}
    for k in dir(m):
        if k.startswith("_"):
            continue
        try:
            v = getattr(m, k)
        except Exception:  # noqa: BLE001 -- a property that needs more than the model
            continue
        if isinstance(v, np.ndarray) and v.dtype != object:
            out[k] = v.copy()
    return out


@pytest.mark.parametrize(
    "name,variant",
    [
        (n, v)
        for n in ("paper.json", "paper_rigid.json", "paper_rigid3.json")
        for v in mjcf.VARIANTS
        if not (v == "contact" and n.startswith("paper_rigid"))
    ],  # fmt: skip
)
def test_the_spec_path_compiles_the_model_its_text_compiles_to(name, variant):
    """``compile_model`` (one parse into MjSpec; contact: calibrated by editing the spec) gives
    the model MuJoCo compiles from the exported text, every array to the bit; a solref off by
    one ulp in the calibrated contact is seen."""
    model = dualarm.load_model(ROOT / "models" / name)
    m, text = mjcf.compile_model(model, variant)
    assert text == mjcf.build(model, variant)
    want = _arrays(mujoco.MjModel.from_xml_string(text))
    got = _arrays(m)
    assert sorted(got) == sorted(want) and len(got) > 100
    for k in want:
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    if variant == "contact":  # the comparison sees a calibrated solref one ulp off
        (k, b), second = mjcf.calibrated_solref(model, m)
        off = mjcf._text(model, variant, ((np.nextafter(k, 0.0), b), second))
        other = mujoco.MjModel.from_xml_string(off).pair_solref
        assert not np.array_equal(other, got["pair_solref"])


def test_elements_are_found_once_and_a_misplaced_sensor_is_named(paper_model):
    from dualarm.reference.elements import Elements

    text = mjcf.build(paper_model, "pads")
    m = mujoco.MjModel.from_xml_string(text)
    el = Elements.of(m, paper_model, "pads", "mine.xml")
    assert len(el.qadr) == len(el.vadr) == 9 and len(el.actuators) == 6
    assert [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in el.pad_slides] == [
        "pad1_slide",
        "pad2_slide",
    ]
    assert el.pad_springs == () and el.torque_adr == () and el.fingers == ()
    moved = text.replace(
        '<force name="pad1_force" site="pad1_site"/>', '<force name="pad1_force" site="pad2_site"/>'
    )
    assert moved != text
    with pytest.raises(ModelError, match="mine.xml: pad1_force: not on the site pad1_site"):
        Elements.of(mujoco.MjModel.from_xml_string(moved), paper_model, "pads", "mine.xml")
    rigid = dualarm.load_model(ROOT / "models" / "paper_rigid.json")
    el = Elements.of(mjcf.compile_model(rigid, "pads")[0], rigid, "pads")
    assert len(el.pad_springs) == 4 and len(el.torque_adr) == 2
