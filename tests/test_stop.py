"""Stop means stop: SIGTERM and SIGINT end ``validate``, ``sweep``, ``sensitivity`` and
``bench`` in every parallel mode with exit 130 within 5 s, whatever the samples' length, with no
process left and the work that finished written; an interrupted run never says PASS or FAIL."""

import json
import re
import signal
import subprocess
import sys
import threading
import time

import psutil
import pytest

from .conftest import MODELS

pytestmark = pytest.mark.e2e

#: Signal to exit, measured here (2 shared cores): 0.1-3.0 s; the promise is 5 s.
LIMIT_S = 5.0


def _start(argv, tmp_path):
    return subprocess.Popen(
        [sys.executable, "-m", "dualarm.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=tmp_path,
    )


def _stop(p, sig, after_s):
    """Send ``sig`` after ``after_s``; the time to exit, the exit code, the output and the
    processes that were the command's children when it was signalled."""
    time.sleep(after_s)
    kids = psutil.Process(p.pid).children(recursive=True)
    t0 = time.perf_counter()
    p.send_signal(sig)
    out, err = p.communicate(timeout=120)
    dt = time.perf_counter() - t0
    _say(p, sig, dt)
    return dt, p.returncode, out.decode(), err.decode(), kids


def _say(p, sig, dt):
    print(
        f"[stop] {' '.join(p.args[3:6])} ... signal {int(sig)}: exit {p.returncode} in {dt:.2f} s"
    )


def _none_left(kids):
    time.sleep(0.2)
    alive = []
    for k in kids:
        try:
            if k.is_running() and k.status() != psutil.STATUS_ZOMBIE:
                alive.append(k)
        except psutil.NoSuchProcess:
            pass
    assert alive == [], alive


SWEEP_MODES = [["--jobs", "1"], ["--jobs", "2"], ["--threads", "2"]]


@pytest.mark.parametrize("mode", SWEEP_MODES, ids=lambda m: " ".join(m))
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["TERM", "INT"])
def test_a_sweep_of_long_samples_stops_within_seconds(tmp_path, mode, sig):
    # paper_rac samples take 10-20 s each here: a sweep that waited for them would take that
    argv = ["sweep", str(MODELS / "paper_rac.json"), "--samples", "50", *mode, "--out", "s",
            "--quiet"]  # fmt: skip
    dt, rc, out, err, kids = _start_stop(argv, tmp_path, sig, 4.0)
    assert rc == 130, err
    assert dt < LIMIT_S, dt
    _none_left(kids)
    doc = json.loads((tmp_path / "s" / "sweep.json").read_text())
    assert doc["interrupted"] is True and doc["gate"] == "interrupted"
    last = out.strip().splitlines()[-1]
    assert "INTERRUPTED" in last and "PASS" not in last and "FAIL" not in last, last


def _start_stop(argv, tmp_path, sig, after_s):
    return _stop(_start(argv, tmp_path), sig, after_s)


def _short(tmp_path):
    """The paper RAC scenario cut to 0.3 s (a sweep sample or sensitivity case of ~1 s)."""
    base = json.loads((MODELS / "paper_rac.json").read_text())
    base.update(t_end=0.3, model=str(MODELS / "paper.json"))
    base["trajectory"] = dict(base["trajectory"], duration=0.3)
    (tmp_path / "short.json").write_text(json.dumps(base))
    return "short.json"


def _start_stop_after_progress(argv, tmp_path, sig, pattern, wait_s=600.0):
    """Start the command and send ``sig`` as soon as its progress on stderr matches
    ``pattern`` (its first finished sample or case): the work that must be kept has finished
    before the signal however slow or loaded this machine (fixed delays came before the first
    finished case on a loaded machine). Returns what :func:`_stop` returns."""
    p = _start(argv, tmp_path)
    err = bytearray()
    seen = threading.Event()

    def read():
        while chunk := p.stderr.read1(4096):
            err.extend(chunk)
            if re.search(pattern, err.decode(errors="replace")):
                seen.set()
        seen.set()  # the command ended on its own: the test's assertions say how

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    assert seen.wait(wait_s), f"no progress matching {pattern!r} within {wait_s} s"
    kids = psutil.Process(p.pid).children(recursive=True)
    t0 = time.perf_counter()
    p.send_signal(sig)
    p.wait(timeout=120)
    dt = time.perf_counter() - t0
    reader.join(timeout=10)
    out = p.stdout.read().decode()
    _say(p, sig, dt)
    return dt, p.returncode, out, err.decode(errors="replace"), kids


def test_a_sweep_keeps_the_samples_that_finished_before_the_signal(tmp_path):
    argv = ["sweep", _short(tmp_path), "--samples", "400", "--jobs", "2", "--out", "s"]
    dt, rc, out, err, kids = _start_stop_after_progress(
        argv, tmp_path, signal.SIGTERM, r"\b[1-9]\d*/400\b"
    )
    assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
    _none_left(kids)
    doc = json.loads((tmp_path / "s" / "sweep.json").read_text())
    assert 1 <= doc["samples_done"] < 400
    assert len(doc["results"]) == doc["samples_done"]
    assert f"{doc['samples_done']}/400 samples" in out


@pytest.mark.parametrize(
    "threads,sig", [("1", signal.SIGTERM), ("2", signal.SIGTERM), ("2", signal.SIGINT)]
)
def test_validate_stops_within_seconds_and_writes_nothing_half_done(tmp_path, threads, sig):
    import os

    env = dict(os.environ, DUALARM_THREADS=threads)
    p = subprocess.Popen(
        [sys.executable, "-m", "dualarm.cli", "validate", "--out", "r", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=tmp_path,
        env=env,
    )
    dt, rc, out, err, kids = _stop(p, sig, 3.0)
    assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
    _none_left(kids)
    assert "INTERRUPTED" in err.strip().splitlines()[-1]
    assert sorted(x.name for x in tmp_path.iterdir()) == []  # no report, no temporary


def test_a_controllers_validate_stops_and_leaves_no_host(tmp_path):
    pd = MODELS.parent / "examples" / "pd_controller.py"
    argv = ["validate", "--scenario", str(MODELS / "paper_rac.json"), "--controller",
            f"{pd}:PDInternalForce", "--out", "r", "--quiet"]  # fmt: skip
    dt, rc, out, err, kids = _start_stop(argv, tmp_path, signal.SIGINT, 6.0)
    assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
    _none_left(kids)


@pytest.mark.parametrize("jobs,sig", [("2", signal.SIGTERM), ("1", signal.SIGINT)])
def test_sensitivity_stops_within_seconds_and_keeps_the_finished_cases(tmp_path, jobs, sig):
    argv = ["sensitivity", "--scenario", _short(tmp_path), "--classes", "link mass,K_stiff",
            "--jobs", jobs, "--out", "n"]  # fmt: skip
    dt, rc, out, err, kids = _start_stop_after_progress(
        argv, tmp_path, sig, r"\[sensitivity\] [1-9]\d*/"
    )
    assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
    _none_left(kids)
    doc = json.loads((tmp_path / "n" / "sensitivity.json").read_text())
    assert doc["interrupted"] is True and 0 < len(doc["cases"]) < doc["cases_requested"]
    assert out.strip().splitlines()[-1].startswith("INTERRUPTED")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["TERM", "INT"])
def test_bench_stops_within_seconds(tmp_path, sig):
    argv = ["bench", "--repeats", "3", "--json", "b.json"]
    dt, rc, out, err, kids = _start_stop(argv, tmp_path, sig, 4.0)
    assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
    _none_left(kids)
    assert not (tmp_path / "b.json").exists()


def test_a_sweep_on_a_dask_cluster_stops_and_cancels_its_tasks(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        argv = ["sweep", str(MODELS / "paper_rac.json"), "--samples", "20", "--scheduler",
                cluster.scheduler_address, "--out", "s"]  # fmt: skip
        dt, rc, out, err, kids = _start_stop(argv, tmp_path, signal.SIGTERM, 8.0)
        assert rc == 130 and dt < LIMIT_S, (rc, dt, err)
        _none_left(kids)
        assert "dashboard" not in err.lower()  # this scheduler has none: no link to nothing
        with distributed.Client(cluster.scheduler_address) as c:
            deadline = time.time() + 10
            while time.time() < deadline and any(c.processing().values()):
                time.sleep(0.2)
            assert not any(c.processing().values())  # the cluster stopped the samples too
    doc = json.loads((tmp_path / "s" / "sweep.json").read_text())
    assert doc["interrupted"] is True and doc["gate"] == "interrupted"
