"""Shared fixtures: the repository paths and the paper model."""

from pathlib import Path

import pytest

import dualarm

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"


@pytest.fixture(scope="session")
def paper_model():
    """The reference model of docs/equations.md."""
    return dualarm.load_model(MODELS / "paper.json")


def literal_rac(tmp_path: Path) -> Path:
    """The paper RAC scenario in its paper-literal form (no tip-velocity feedback, no squeeze
    damping; docs/equations.md), written to ``tmp_path``: it diverges at about 0.5 s."""
    import json

    doc = json.loads((MODELS / "paper_rac.json").read_text())
    doc["name"] = "paper_rac_literal"
    doc["model"] = json.loads((MODELS / "paper.json").read_text())
    doc["controller"]["switches"] = {"tip_velocity_feedback": False, "squeeze_damping": False}
    p = tmp_path / "literal.json"
    p.write_text(json.dumps(doc))
    return p
