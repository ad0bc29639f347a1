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


#: The test tiers (pyproject.toml registers them; every test carries exactly one).
TIERS = {
    "unit": "no MuJoCo closed loop and no suite; well under a second each (`make check`)",
    "e2e": "closed loops, suites, the command line end to end",
    "release": "the built wheel installed, the browser screenshot, the viewer under Xvfb",
}
#: Per-test time limits by tier (pytest-timeout): a hang is a failure naming the test. The
#: e2e limit is a few times the longest e2e test measured on a loaded machine (about 4 min).
TIMEOUT_S = {"unit": 60, "e2e": 900, "release": 1200}


def pytest_collection_modifyitems(config, items):
    """Fail the collection of any test without exactly one tier marker, and give each test its
    tier's time limit unless it sets its own."""
    bad = []
    for item in items:
        tiers = {m.name for m in item.iter_markers() if m.name in TIERS}
        if len(tiers) != 1:
            bad.append(f"{item.nodeid}: {sorted(tiers) or 'no tier'}")
            continue
        if item.get_closest_marker("timeout") is None:
            item.add_marker(pytest.mark.timeout(TIMEOUT_S[tiers.pop()]))
    if bad:
        raise pytest.UsageError(
            "every test needs exactly one tier marker (unit, e2e, release):\n  " + "\n  ".join(bad)
        )
