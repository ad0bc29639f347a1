"""Shared fixtures: the repository paths, the paper model, the results computed once per test
session (the README's folder and its `--suite all` run), short scenarios for behaviour tests,
and the tiers every test carries."""

import fcntl
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

import dualarm

# The signal tests send Ctrl-C (SIGINT) to commands, which, as a shell's background job, keep
# an inherited SIG_IGN on purpose (``dualarm.cli``: "not if ignored"). A test session started
# so (`make test &` in a non-interactive shell, nohup) would then see those commands ignore
# it: the session restores Python's own handler once, here, as in a foreground terminal, so
# every process it starts receives SIGINT.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"
README = (ROOT / "README.md").read_text()


def short_scenario(folder: Path, t_end: float = 0.1, base: str = "paper_rac.json", **keys) -> Path:
    """A shipped scenario cut to ``t_end`` seconds (its trajectory too), its model inline by
    path, written to ``folder/short.json``: for the tests of an exit code, a message, a file
    layout, a signal or an untrusted input, which need a run, not a long one. ``keys`` replace
    top-level keys (``name``, ...)."""
    doc = json.loads((MODELS / base).read_text())
    doc.update(t_end=t_end, name=f"short_{Path(base).stem}", model=str(MODELS / "paper.json"))
    doc["trajectory"] = dict(doc["trajectory"], duration=t_end)
    doc.update(keys)
    p = folder / "short.json"
    p.write_text(json.dumps(doc))
    return p


def one_line_2(argv, capsys, *needles):
    """``dualarm argv`` exits 2 with one line on stderr (no traceback) holding every needle."""
    from dualarm.cli import main

    assert main(argv) == 2, argv
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    for n in needles:
        assert n in err, (n, err)


@pytest.fixture()
def no_new_children():
    """Fails the test if it leaves a process of its own behind (hosts, workers)."""
    before = {p.pid for p in psutil.Process().children(recursive=True)}
    yield
    left = [p for p in psutil.Process().children(recursive=True) if p.pid not in before]
    assert left == [], left


def sigint_default() -> None:
    """In a command's child before exec: SIGINT back to its default (a shell that started
    pytest in the background ignores SIGINT for everything below it, and Python keeps an
    ignored SIGINT)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def say_stop(p, sig, dt):
    """Print what a stop test measured (pytest -s, or the log of a failing test)."""
    print(
        f"[stop] {' '.join(p.args[3:6])} ... signal {int(sig)}: exit {p.returncode} in {dt:.2f} s"
    )


def signal_after_progress(p, sig, pattern, wait_s=600.0):
    """Send ``sig`` to the command ``p`` as soon as its progress on stderr matches ``pattern``
    (the state the test needs: its runs under way, its first finished sample or case), never
    after a fixed delay, which came too early on a loaded machine. The time from the signal to
    the exit, the exit code, the output and the processes that were the command's children
    when it was signalled."""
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
    say_stop(p, sig, dt)
    return dt, p.returncode, out, err.decode(errors="replace"), kids


def _shared_root(tmp_path_factory) -> Path:
    """The folder every xdist worker of this session sees (the plain session's own base)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def once_per_session(tmp_path_factory, name: str, make) -> Path:
    """``make(folder)`` run once per test session, whichever worker asks first (a file lock;
    the others wait and reuse it); its JSON-able result is kept beside. Returns the folder."""
    root = _shared_root(tmp_path_factory)
    folder, done = root / f"once-{name}", root / f"once-{name}.json"
    with open(root / f"once-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            folder.mkdir(exist_ok=True)
            done.write_text(json.dumps(make(folder)))
    return folder


def once_result(folder: Path):
    """The result :func:`once_per_session` kept for ``folder``."""
    return json.loads(folder.with_name(folder.name + ".json").read_text())


def readme_commands() -> list[str]:
    """Every command line of the README's ``sh`` blocks (continuations joined, comments off)."""
    out = []
    for block in re.findall(r"^```sh\n(.*?)^```", README, flags=re.S | re.M):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("  #", 1)[0].strip()
            if line:
                out.append(line)
    return out


#: The README commands running now (their own process groups), ended with the session.
_RUNNING: list[subprocess.Popen] = []


def run_readme_command(cmd: str, folder: Path) -> dict:
    """Run one README command as written in ``folder``; its exit code and output's tails."""
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env['PATH']}"
    env["GITHUB_STEP_SUMMARY"] = str(folder / "step_summary.md")
    p = subprocess.Popen(["bash", "-c", cmd], cwd=folder, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)  # fmt: skip
    _RUNNING.append(p)
    try:
        out, err = p.communicate(timeout=900)
    finally:
        _RUNNING.remove(p)
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    return {"cmd": cmd, "rc": p.returncode, "stdout": out[-4000:], "stderr": err[-4000:]}


def _make_readme_folder(d: Path) -> dict:
    for name in ("models", "examples", "include", "Cargo.toml", "Cargo.lock", "rust_core",
                 "bindings", "target"):  # fmt: skip
        (d / name).symlink_to(ROOT / name)
    (d / "my_arms.xml").write_text((ROOT / "mjcf" / "paper_pads.xml").read_text())
    return {}


@pytest.fixture(scope="session")
def readme_folder(tmp_path_factory) -> Path:
    """A scratch folder that looks like the repository (``models/``, ``examples/``, the Cargo
    workspace linked in) where the README's commands run as written, once per session."""
    return once_per_session(tmp_path_factory, "readme", _make_readme_folder)


#: The README's command that runs the paper, rigid and spatial suites, whose report the tests of the
#: paper suite, its floors and its exit-0 path read (the suites run once per test session).
SUITE_ALL = next(c for c in readme_commands() if c.startswith("dualarm validate --suite all"))


def _suite_all_marker(tmp_path_factory) -> Path:
    """:data:`SUITE_ALL` run once per session (:func:`once_per_session`) in the README's folder."""
    folder = once_per_session(tmp_path_factory, "readme", _make_readme_folder)
    return once_per_session(
        tmp_path_factory, "suite-all", lambda _: run_readme_command(SUITE_ALL, folder)
    )


def pytest_collection_finish(session):
    """When a selected test reads :func:`suite_all`, start the suite at once in a thread of
    every worker (the first to take its lock runs it, the others' threads wait on the lock):
    the workers run the other tests meanwhile instead of both waiting for it at their first
    test that reads it. The suite's own process is ended with the session
    (:func:`pytest_unconfigure`)."""
    if any("suite_all" in getattr(item, "fixturenames", ()) for item in session.items):
        factory = session.config._tmp_path_factory
        threading.Thread(target=_suite_all_marker, args=(factory,), daemon=True).start()


def pytest_unconfigure(config):
    """End a README command still running in the background (an interrupted session)."""
    for p in list(_RUNNING):
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.fixture(scope="session")
def suite_all(tmp_path_factory, readme_folder) -> dict:
    """The README's ``dualarm validate --suite all ...`` run once per session in the README's
    folder: its exit code and output (``rc``, ``stdout``, ``stderr``), the report's folder
    (``out``) and its parsed ``report.json`` (``doc``)."""
    marker = _suite_all_marker(tmp_path_factory)
    res = once_result(marker)
    out = readme_folder / "reports" / "all"
    doc = json.loads((out / "report.json").read_text()) if res["rc"] in (0, 1) else None
    return dict(res, out=out, doc=doc)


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
