"""Every verdict earned: a check that could not fail on the run is "not applicable" (severity
``na``, with its reason), never a pass, and counted apart everywhere; "beats" needs a margin
above the comparison's noise; a pass never shows ``inf`` as its ratio.

The audit (README, 'Not applicable is not a pass'): each kind of check that could not fail on
some valid input, planted here once:

- the null-motion claims at ``kappa = 0`` (the run compared with itself),
- the null-motion claims with ``r = 0`` (no null space),
- the null-motion claims under a controller of your own (it makes none),
- an L4 window (``V_I_settle_time``, ``null_from``) the run never reaches,
- an L3 window (``V_I`` after 50 ms) the run never reaches, and the convergence check then.
"""

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from dualarm.cli import main
from dualarm.gate.checks import Check, ratio, summary, summary_line
from dualarm.levels.claims import l4_checks, w_noise
from dualarm.outputs import ci
from dualarm.paths import TOLERANCES_FILE

from .conftest import MODELS, ROOT

SCEN = json.loads((MODELS / "paper_rac.json").read_text())
TOL = json.loads(TOLERANCES_FILE.read_text())


def _scenario(tmp_path, **kw):
    doc = dict(SCEN, model=str(MODELS / "paper.json"), name=kw.pop("name", "planted"))
    t_end = kw.pop("t_end", 1.2)
    doc["t_end"] = t_end
    doc["trajectory"] = dict(SCEN["trajectory"], duration=min(t_end, 1.0))
    doc["controller"] = json.loads(json.dumps(SCEN["controller"]))
    doc["controller"]["gains"].update(kw)
    p = tmp_path / "s.json"
    p.write_text(json.dumps(doc))
    return p


def _run(tmp_path, scen, *extra):
    out = tmp_path / "r"
    argv = ["validate", "--scenario", str(scen), "--variant", "pads", "--out", str(out),
            "--junit", str(tmp_path / "j.xml"), "--quiet", *extra]  # fmt: skip
    rc = main(argv)
    return rc, json.loads((out / "report.json").read_text())


def _by_name(doc):
    return {c["name"]: c for c in doc["checks"]}


@pytest.mark.e2e
def test_kappa_zero_makes_the_null_claims_not_applicable_everywhere(tmp_path, capsys):
    rc, doc = _run(tmp_path, _scenario(tmp_path, kappa=0.0))
    out = capsys.readouterr().out
    assert rc == 0
    checks = _by_name(doc)
    for plant in ("rust", "mujoco-pads"):
        for label in ("null motion beats kappa = 0", "null velocity tracking"):
            c = checks[f"L4 {plant} {label}"]
            assert c["severity"] == "na" and "kappa = 0" in c["na"], c
    na = [c for c in doc["checks"] if c["severity"] == "na"]
    assert doc["summary"]["gate"]["na"] == len(na) == 4
    assert doc["summary"]["gate"]["pass"] == sum(c["severity"] == "pass" for c in doc["checks"])
    assert f"{len(na)} not applicable" in out and "N/A" in out
    assert "inf" not in out  # no ratio of a pass is infinite
    skipped = ET.parse(tmp_path / "j.xml").getroot().iter("skipped")
    assert len(list(skipped)) == 4  # JUnit: skipped, not passed
    html = (tmp_path / "r" / "report.html").read_text()
    assert "Not applicable" in html
    assert "4 not applicable" in ci.markdown(doc)


@pytest.mark.e2e
def test_windows_the_run_never_reaches_are_not_applicable(tmp_path):
    rc, doc = _run(tmp_path, _scenario(tmp_path, t_end=0.03))  # V_I is compared after 50 ms
    checks = _by_name(doc)
    assert checks["L3 pads V_I"]["severity"] == "na"
    assert "before the window after 0.05 s" in checks["L3 pads V_I"]["na"]
    assert checks["L4 rust V_I within 1%"]["severity"] == "na"
    assert checks["L4 rust null velocity tracking"]["severity"] == "na"
    # the other signals still apply, and their convergence check with them
    assert checks["L3 pads joints"]["severity"] != "na"
    assert checks["L3 pads reference converged"]["severity"] != "na"
    assert not any(isinstance(c["value"], str) and c["severity"] == "pass" for c in doc["checks"])


@pytest.mark.e2e
def test_your_controller_makes_no_null_claim_and_gets_no_pass_for_one(tmp_path):
    pd = ROOT / "examples" / "pd_controller.py"
    rc, doc = _run(tmp_path, _scenario(tmp_path), "--controller", f"{pd}:PDInternalForce")
    null = [c for c in doc["checks"] if "null" in c["name"] or "manipulability" in c["name"]]
    assert null and all(c["severity"] == "na" for c in null)


def _trace(n=100, null_width=1, w_end=0.2):
    t = np.arange(n) * 0.01
    return {
        "t": t,
        "e": np.zeros((n, 3)),
        "V_I": np.full((n, 1), 10.0),
        "V_Id": np.full((n, 1), 10.0),
        "delta": np.full((n, 2), 1e-3),
        "n_dot": np.zeros((n, 2 * null_width)),
        "n_dot_d": np.ones((n, 2 * null_width)),
        "w": np.vstack([np.full((n - 1, 2), 0.1), np.full((1, 2), w_end)]),
        "failure": None,
    }


@pytest.mark.unit
def test_r_zero_makes_the_null_claims_not_applicable():
    b = TOL["L4"]["default"]
    checks = l4_checks("s", "rust", _trace(null_width=0), _trace(), b, 1.0)
    null = [c for c in checks if "null" in c.name]
    assert len(null) == 2 and all(c.severity == "na" and "r = 0" in c.na for c in null)


@pytest.mark.unit
def test_beats_needs_a_margin_above_the_noise_a_tie_fails():
    b = dict(TOL["L4"]["default"], w_advantage_min=0.0)
    tie = l4_checks("s", "rust", _trace(), _trace(), b, 1.0, w_noise=1e-9)
    c = next(c for c in tie if "beats" in c.name)
    assert c.value == 0.0 and c.budget == pytest.approx(6e-9) and c.severity != "pass"
    win = l4_checks("s", "rust", _trace(w_end=0.2), _trace(w_end=0.19), b, 1.0, w_noise=1e-9)
    assert next(c for c in win if "beats" in c.name).severity == "pass"
    # the noise itself is measured: a run against its step-halving rerun
    assert w_noise(_trace(w_end=0.2), _trace(w_end=0.2 * (1 + 1e-7))) == pytest.approx(1e-7)
    assert math.isnan(w_noise(_trace(), None))


@pytest.mark.unit
def test_a_negative_budget_is_the_weaker_claim_and_named_so():
    b = dict(TOL["L4"]["default"], w_advantage_min=-5e-3)
    checks = l4_checks("s", "rust", _trace(), _trace(), b, 1.0, w_noise=1e-3)
    c = next(c for c in checks if "kappa = 0" in c.name)
    assert c.name == "L4 rust null motion keeps w vs kappa = 0" and c.budget == -5e-3
    assert c.severity == "pass"


@pytest.mark.unit
def test_not_applicable_is_counted_apart_and_ratios_are_finite_for_passes():
    cs = [
        Check("a", "L4", 1.0, 2.0),
        Check.not_applicable("b", "L4", 0.0, "1", "s", "kappa = 0"),
        Check("c", "L4", -1e-3, -5e-3, kind="min"),
        Check("d", "L4", 0.5, 0.0, kind="min"),
    ]
    s = summary(cs)
    assert s["gate"] == {"pass": 3, "warn": 0, "fail": 0, "na": 1} and s["verdict"] == "pass"
    assert summary_line(s) == "PASS: gate 3 pass, 0 warn, 0 fail, 1 not applicable"
    assert [ratio(c) for c in cs if c.severity == "pass"] == [0.5, 0.2, 0.0]
    assert math.isnan(ratio(cs[1]))
    assert ratio(Check("e", "L4", -6e-3, -5e-3, kind="min")) == pytest.approx(1.2)
