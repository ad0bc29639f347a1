"""Strict inputs: an unknown key in any model, scenario, tolerance or ranges file is an error
naming the file, the JSON path and the nearest valid key; the shipped JSON Schemas are the
loaders' own definitions (no drift)."""

import json

import pytest

import dualarm
from dualarm import schemas
from dualarm.cli import main
from dualarm.errors import ValidationError
from dualarm.gate.checks import load_tolerances
from dualarm.tools import sweep

from .conftest import MODELS, ROOT

pytestmark = pytest.mark.unit


@pytest.mark.parametrize("name", schemas.NAMES)
def test_committed_schemas_match_the_definitions(name):
    committed = json.loads((ROOT / "schemas" / f"{name}.schema.json").read_text())
    assert committed == schemas.json_schema(name), f"run: dualarm schema {name} -o schemas/..."


def test_schemas_forbid_unknown_keys():
    for name in schemas.NAMES:
        assert schemas.json_schema(name)["additionalProperties"] is False


def test_misspelt_switch_exits_2_naming_path_and_nearest_key(tmp_path, capsys):
    doc = json.loads((MODELS / "paper_rac.json").read_text())
    doc["controller"]["switches"]["tip_velocity_feedbak"] = doc["controller"]["switches"].pop(
        "tip_velocity_feedback"
    )
    doc["model"] = str(MODELS / "paper.json")
    f = tmp_path / "typo.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(dualarm.ModelError, match="did you mean"):
        dualarm.load_scenario(f)
    assert main(["validate", "--scenario", str(f), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "controller.switches.tip_velocity_feedbak" in err
    assert '"tip_velocity_feedback"' in err
    assert not (tmp_path / "r").exists()


def test_unknown_key_in_an_inline_model_is_named(tmp_path):
    doc = json.loads((MODELS / "paper_impedance.json").read_text())
    model = json.loads((MODELS / "paper.json").read_text())
    model["object"]["mas"] = 2.0
    doc["model"] = model
    with pytest.raises(dualarm.ModelError, match=r"model\.object\.mas.*did you mean \"mass\""):
        dualarm.scenario_from_json(json.dumps(doc), "inline.json", MODELS)


def test_tolerance_file_typo_is_named(tmp_path):
    doc = json.loads((ROOT / "validate" / "dualarm" / "gate" / "tolerances.json").read_text())
    doc["L3"]["pads"]["abs_min"]["object_positon"] = 1e-7
    f = tmp_path / "tol.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(
        ValidationError, match=r"L3\.pads\.abs_min\.object_positon.*object_position"
    ):
        load_tolerances(f)
    doc["L3"]["pads"]["abs_min"].pop("object_positon")
    doc["L3"]["pads"]["k"] = "three"
    f.write_text(json.dumps(doc))
    with pytest.raises(ValidationError, match=r"L3\.pads\.k = 'three': expected positive"):
        load_tolerances(f)


def test_ranges_file_typo_is_named(tmp_path):
    doc = json.loads(sweep.RANGES_FILE.read_text())
    doc["K_stif"] = doc.pop("K_stiff")
    f = tmp_path / "r.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(ValidationError, match="K_stif: unknown key; did you mean 'K_stiff'"):
        sweep.load_ranges(f)
    assert (
        main(
            [
                "sweep",
                str(MODELS / "paper_rac.json"),
                "--ranges",
                str(f),
                "--samples",
                "1",
                "--out",
                str(tmp_path / "s"),
            ]
        )
        == 2
    )
    assert not (tmp_path / "s").exists()


def test_every_shipped_file_loads_strictly():
    for f in sorted(MODELS.glob("*.json")):
        doc = json.loads(f.read_text())
        if "arms" in doc:
            dualarm.load_model(f)
        else:
            dualarm.load_scenario(f)
    load_tolerances()
    sweep.load_ranges()
