"""Sweeps: deterministic for a seed whatever the jobs or scheduler, interruptible, and the
worst sample reproduces alone."""

import json

import pytest

from dualarm import suite
from dualarm.cli import main
from dualarm.tools import sweep

from .conftest import MODELS, literal_rac, short_scenario


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """The sweeps' base: the paper impedance scenario cut to 0.3 s (what these tests show, the
    same results for any jobs, threads, loop or scheduler, needs samples, not long ones)."""
    return short_scenario(tmp_path_factory.mktemp("base"), 0.3, "paper_impedance.json")


def _values(doc):
    return [
        (r["index"], r["params"], [(c["name"], c["value"]) for c in r["checks"]])
        for r in doc["results"]
    ]


@pytest.fixture(scope="module")
def serial(base):
    return sweep.run(base, samples=4, seed=7, jobs=1)


@pytest.mark.e2e
def test_samples_are_perturbed_within_the_ranges(serial):
    ranges = sweep.load_ranges()
    for r in serial["results"]:
        p = r["params"]
        assert all(
            ranges["link_mass"][0] <= f <= ranges["link_mass"][1]
            for f in p["arm1_mass_factors"] + p["arm2_mass_factors"]
        )
        assert ranges["K_stiff"][0] <= p["K_stiff_factor"] <= ranges["K_stiff"][1]
        assert ranges["V_Id"][0] <= p["V_Id"] <= ranges["V_Id"][1]
        assert r["checks"], r["failure"]
    assert len({json.dumps(r["params"]) for r in serial["results"]}) == 4


@pytest.mark.e2e
def test_same_seed_same_results_for_any_jobs(base, serial):
    parallel = sweep.run(base, samples=4, seed=7, jobs=2)
    assert _values(parallel) == _values(serial)
    other = sweep.run(base, samples=2, seed=8, jobs=1)
    assert _values(other)[0][1] != _values(serial)[0][1]


@pytest.mark.e2e
def test_one_sample_runs_alone_as_in_the_whole_sweep(base, serial, tmp_path, capsys):
    """``--sample K``: sample K of the sweep of ``--seed`` alone, value for value (a 3-D
    sample has no scenario file to reproduce it; this is how either dimension re-runs one)."""
    alone = sweep.run(base, samples=1, seed=7, only=2)
    assert alone["sample"] == 2 and alone["samples_done"] == 1
    assert _values(alone) == _values(serial)[2:3]
    argv = ["sweep", str(base), "--seed", "7", "--sample", "1", "--samples", "2"]
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    assert "--sample K runs one sample of the sweep: not with --samples" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.e2e
def test_threads_of_one_process_give_the_same_results(base, serial):
    """Samples in two threads (the native loop releases the GIL), the Python reference loop,
    and both at once: every sample's checks are the serial run's, value for value."""
    threaded = sweep.run(base, samples=4, seed=7, threads=2)
    assert threaded["threads"] == 2
    assert _values(threaded) == _values(serial)


@pytest.mark.e2e
def test_the_python_loop_gives_the_same_results(base, serial, monkeypatch):
    monkeypatch.setenv("DUALARM_MUJOCO_LOOP", "python")
    assert _values(sweep.run(base, samples=2, seed=7, jobs=1)) == _values(serial)[:2]


@pytest.mark.e2e
def test_dask_local_cluster_equals_local_pool(base, serial):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        doc = sweep.run(base, samples=4, seed=7, scheduler=cluster.scheduler_address)
    assert _values(doc) == _values(serial)


@pytest.mark.e2e
def test_interrupt_keeps_finished_samples(base, monkeypatch):
    real = sweep.run_sample
    calls = []

    def flaky(task):
        calls.append(task[4])
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(sweep, "run_sample", flaky)
    doc = sweep.run(base, samples=5, seed=7, jobs=1)
    assert doc["interrupted"] is True
    assert [r["index"] for r in doc["results"]] == [0, 1]


@pytest.mark.e2e
def test_worst_sample_reproduces_alone(tmp_path, serial):
    out = sweep.write(serial, tmp_path / "sweep")
    assert (out / "report.html").exists() and (out / "histograms.png").stat().st_size > 0
    worst = out / "worst_01.json"
    assert worst.exists()
    idx = serial["worst"][0]["index"]
    sample = next(r for r in serial["results"] if r["index"] == idx)
    rc = main(
        [
            "validate",
            "--scenario",
            str(worst),
            "--variant",
            "pads",
            "--out",
            str(tmp_path / "rep"),
            "--quiet",
        ]
    )
    assert rc in (0, 1)
    rep = json.loads((tmp_path / "rep" / "report.json").read_text())
    got = {c["name"]: c["value"] for c in rep["checks"]}
    for c in sample["checks"]:
        assert got[c["name"]] == c["value"], c["name"]
    assert suite.SUITES["paper"]  # the suite module is importable alongside


@pytest.mark.e2e
def test_cli_sweep(base, tmp_path):
    rc = main(
        [
            "sweep",
            str(base),
            "--samples",
            "2",
            "--seed",
            "3",
            "--jobs",
            "1",
            "--out",
            str(tmp_path / "s"),
            "--quiet",
        ]
    )
    assert rc == 0
    doc = json.loads((tmp_path / "s" / "sweep.json").read_text())
    assert doc["schema"] == "dualarm.sweep/2" and doc["samples_done"] == 2
    from dualarm.outputs.output_schemas import SWEEP, conforms

    assert conforms(doc, SWEEP) == []
    assert main(["sweep", str(base), "--samples", "0"]) == 2


@pytest.mark.e2e
def test_sweep_gates_on_the_fail_rate(tmp_path, capsys):
    base = literal_rac(tmp_path)  # every sample fails its `run completed` checks
    argv = ["sweep", str(base), "--samples", "2", "--jobs", "1", "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 1
    doc = json.loads((tmp_path / "a" / "sweep.json").read_text())
    assert doc["verdicts"]["fail"] == 2 and doc["gate"] == "fail" and doc["fail_rate"] == 1.0
    assert "FAIL" in capsys.readouterr().out
    # the same samples pass the gate when the user allows every sample to fail
    assert main([*argv, "--out", str(tmp_path / "b"), "--max-fail-rate", "1"]) == 0
    assert main([*argv, "--out", str(tmp_path / "c"), "--max-fail-rate", "1.5"]) == 2


@pytest.mark.unit
def test_sample_verdict_counts_only_gating_checks():
    def c(sev, gate=True):
        return {"severity": sev, "gate": gate}

    assert sweep.sample_verdict({"checks": [c("pass"), c("fail", gate=False)]}) == "pass"
    assert sweep.sample_verdict({"checks": [c("pass"), c("warn")]}) == "warn"
    assert sweep.sample_verdict({"checks": [c("warn"), c("fail")]}) == "fail"
    assert sweep.sample_verdict({"checks": []}) == "fail"  # could not run


@pytest.mark.unit
def test_progress_bar_shows_rate_eta_and_live_counts(tmp_path):
    import io

    buf = io.StringIO()
    bar = sweep.Progress(3, enabled=True, file=buf)
    bar.bar.mininterval = 0
    for sev in ("pass", "fail", "warn"):
        bar.sample({"checks": [{"severity": sev, "gate": True}]})
    bar.close()
    text = buf.getvalue()
    assert "3/3" in text and "sample/s" in text or "s/sample" in text
    assert "pass=1" in text and "warn=1" in text and "fail=1" in text
    assert "<00:00" in text  # the ETA field


@pytest.mark.e2e
def test_sweep_runs_your_controller_on_every_sample(tmp_path):
    from .conftest import ROOT

    pd = f"{ROOT / 'examples' / 'pd_controller.py'}:PDInternalForce"
    argv = ["sweep", str(MODELS / "paper_rac.json"), "--samples", "2", "--jobs", "2", "--quiet"]
    # the example PD is tuned for the paper's model: on sample 0 of seed 0 its internal force
    # settles too slowly (V_I 13 % off after 1 s), a gating failure; allow it here
    rc = main([*argv, "--controller", pd, "--out", str(tmp_path / "a"), "--max-fail-rate", "1"])
    assert rc == 0
    doc = json.loads((tmp_path / "a" / "sweep.json").read_text())
    assert doc["controller"] == pd and sum(doc["verdicts"].values()) == 2
    assert doc["verdicts"] == {"pass": 1, "warn": 0, "fail": 1}
    checks = doc["results"][0]["checks"]
    assert "L3 pads V_I" in {c["name"] for c in checks}
    assert all(c["severity"] == "na" for c in checks if "null" in c["name"])  # not its claims
    assert main([*argv, "--controller", "no_such_module:X", "--out", str(tmp_path / "b")]) == 2
    assert not (tmp_path / "b").exists()


@pytest.mark.unit
def test_a_rigid_base_keeps_its_three_internal_force_components():
    base = json.loads((MODELS / "paper_rigid_shear_rac.json").read_text())
    model = json.loads((MODELS / "paper_rigid.json").read_text())
    doc, params = sweep.sample_documents(base, model, sweep.load_ranges(), 3, 0)
    vid = doc["force"]["V_Id"]
    assert len(vid) == 3 and vid[0] == params["V_Id"]
    assert vid[1] / vid[0] == pytest.approx(0.2) and vid[2] / vid[0] == pytest.approx(0.02)
    point, pp = sweep.sample_documents(
        json.loads((MODELS / "paper_rac.json").read_text()),
        json.loads((MODELS / "paper.json").read_text()),
        sweep.load_ranges(),
        3,
        0,
    )
    assert point["force"]["V_Id"] == [pp["V_Id"]]  # a point grasp: the compression alone


@pytest.mark.unit
def test_a_rigid_base_draws_from_the_rigid_ranges():
    # the rigid grasp's default ranges: the point grasp's with K_stiff up to 2 x (not 3 x),
    # inside RAC's stability edge at 1 kHz; every other range the same
    rigid = json.loads((MODELS / "paper_rigid.json").read_text())
    point = json.loads((MODELS / "paper.json").read_text())
    assert sweep.default_ranges_file(rigid).name == "sweep_ranges_rigid.json"
    assert sweep.default_ranges_file(point).name == "sweep_ranges.json"
    r, p = (sweep.load_ranges(sweep.default_ranges_file(m)) for m in (rigid, point))
    assert r["K_stiff"] == [0.3, 2.0] and p["K_stiff"] == [0.3, 3.0]
    assert {k: v for k, v in r.items() if k not in ("K_stiff", "doc")} == {
        k: v for k, v in p.items() if k not in ("K_stiff", "doc")
    }
    base = json.loads((MODELS / "paper_rigid_shear_rac.json").read_text())
    ks = [sweep.sample_documents(base, rigid, r, 0, i)[1]["K_stiff_factor"] for i in range(50)]
    assert 0.3 <= min(ks) and max(ks) <= 2.0 and max(ks) > 1.5


@pytest.mark.unit
def test_the_summary_says_how_to_re_run_a_failed_sample_alone():
    import io

    from dualarm.gate.checks import Check

    def result(index, value):
        check = Check("L3 joints", "L3", value, 1.0, "rad").to_json()
        return {"index": index, "name": f"s{index}", "params": {}, "checks": [check],
                "failure": None}  # fmt: skip

    results = [result(0, 0.5), result(1, 3.0), result(2, 1.5)]  # pass, fail, warn
    doc = sweep.aggregate(results, MODELS / "paper_rac.json", 3, 5, 1, None, False, 1.0)
    out = io.StringIO()
    sweep.print_summary(doc, out)
    assert f"re-run one: dualarm sweep {doc['base']} --seed 5 --sample 1\n" in out.getvalue()
    doc3 = sweep.aggregate(results, MODELS / "paper_rac.json", 3, 5, 1, None, False, 1.0,
                           strict=True) | {"levels": ["L2"]}  # fmt: skip
    out = io.StringIO()
    sweep.print_summary(doc3, out)
    assert "--seed 5 --sample 1 --levels l2\n" in out.getvalue()
    out = io.StringIO()
    sweep.print_summary(sweep.aggregate(results[:1], MODELS / "paper_rac.json", 1, 5, 1, None,
                                        False, 1.0), out)  # fmt: skip
    assert "re-run" not in out.getvalue()  # nothing failed
