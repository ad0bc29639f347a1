"""Bad model files and bad arrays give named errors, never a panic or NaN."""

import json

import numpy as np
import pytest

import dualarm
from dualarm.errors import DimensionError, ModelError, NonFiniteError

from .conftest import MODELS

pytestmark = pytest.mark.unit

PAPER = json.loads((MODELS / "paper.json").read_text())


def write(tmp_path, doc, name="bad.json"):
    p = tmp_path / name
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return p


def mutated(path, value):
    doc = json.loads(json.dumps(PAPER))
    node = doc
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return doc


CASES = [
    ("missing field", ("contact", "K_stiff"), KeyError, "contact.K_stiff", "missing"),
    ("wrong type", ("object", "mass"), "heavy", "object.mass", "expected a number"),
    ("negative mass", ("arms", 0, "masses"), [20.0, -10.0, 10.0], "arms[0].masses[1]", "positive"),
    ("zero length", ("arms", 1, "lengths"), [0.3, 0.0, 0.2], "arms[1].lengths[1]", "positive"),
    ("wrong array length", ("arms", 0, "masses"), [20.0, 10.0], "arms[0].masses", "expected 3"),
    ("bad grasp type", ("object", "grasp"), "glue", "object.grasp", "point"),
    ("bad elbow", ("grasp", "elbow"), [1, 0], "grasp.elbow[1]", "+1 or -1"),
    ("negative damping", ("contact", "D_stiff"), -1.0, "contact.D_stiff", ">= 0"),
]


@pytest.mark.parametrize(
    ("label", "path", "value", "json_path", "reason"), CASES, ids=[c[0] for c in CASES]
)
def test_bad_model_file_names_file_path_and_value(tmp_path, label, path, value, json_path, reason):
    p = write(tmp_path, mutated(path, value))
    with pytest.raises(ModelError) as e:
        dualarm.load_model(p)
    err = e.value
    assert isinstance(err, ValueError)
    assert err.file == str(p)
    assert err.path == json_path
    assert reason in str(err)
    assert str(p) in str(err)
    if value is not KeyError:
        assert err.value != "<missing>"


def test_malformed_json_gives_line(tmp_path):
    p = write(tmp_path, '{"name": "x",\n "arms": [1, }')
    with pytest.raises(ModelError) as e:
        dualarm.load_model(p)
    assert e.value.line == 2
    assert "malformed JSON" in str(e.value)


def test_nan_in_json_is_malformed(tmp_path):
    text = (MODELS / "paper.json").read_text().replace('"mass": 2.0', '"mass": NaN')
    with pytest.raises(ModelError, match="malformed JSON"):
        dualarm.load_model(write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(ModelError, match="cannot read"):
        dualarm.load_model(tmp_path / "nope.json")


def test_unreachable_grasp(tmp_path):
    p = write(tmp_path, mutated(("grasp", "object_pose"), [0.0, 1.5, 0.0]))
    model = dualarm.load_model(p)
    with pytest.raises(dualarm.UnreachableError) as e:
        model.initial_grasp()
    assert e.value.arm == 0
    assert e.value.distance > 0.55


@pytest.mark.parametrize("bad", [[0.1, 0.2], np.zeros(4), np.zeros((3, 1)), "abc", None])
def test_bad_array_shapes_raise_value_error(paper_model, bad):
    arm = paper_model.arms[0]
    with pytest.raises(ValueError, match="expected 3"):
        arm.jacobian(bad)


def test_dimension_error_says_expected_and_got(paper_model):
    with pytest.raises(DimensionError) as e:
        paper_model.arms[1].mass_matrix([0.1, 0.2])
    assert (e.value.expected, e.value.got) == (3, 2)
    assert "expected 3 values, got 2" in str(e.value)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_state_is_refused(paper_model, bad):
    with pytest.raises(NonFiniteError) as e:
        paper_model.arms[0].bias([0.1, 0.2, 0.3], [0.0, bad, 0.0])
    assert e.value.what == "qd"
    assert e.value.index == 1


def test_lists_tuples_and_arrays_are_accepted(paper_model):
    arm = paper_model.arms[0]
    a = arm.tip([0.1, 0.2, 0.3])
    np.testing.assert_array_equal(a, arm.tip((0.1, 0.2, 0.3)))
    np.testing.assert_array_equal(a, arm.tip(np.array([0.1, 0.2, 0.3])))
    np.testing.assert_array_equal(a, arm.tip(np.array([0.1, 0.2, 0.3, 9.0])[:3]))
