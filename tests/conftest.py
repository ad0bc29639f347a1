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
