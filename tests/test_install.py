"""The package as a user installs it: a wheel built from this checkout, installed into a fresh
virtual environment outside the repository, run from an unrelated folder."""

import json
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from .conftest import ROOT, readme_commands

pytestmark = pytest.mark.release


def _run(cmd, cwd, timeout=600):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python, dualarm script, an unrelated working folder) of a fresh venv with the wheel."""
    base = tmp_path_factory.mktemp("wheel")
    wheels = base / "dist"
    r = _run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w", str(wheels)],
        base,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = wheels.glob("dualarm-*.whl")
    env_dir = base / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    r = _run([str(py), "-m", "pip", "install", "-q", str(wheel)], base)
    assert r.returncode == 0, r.stderr[-2000:]
    work = base / "elsewhere"
    work.mkdir()
    yield py, env_dir / "bin" / "dualarm", work
    # the venv and the wheel (about 310 MB) made here go when the module is done, not at the
    # session's end: a fresh CI machine's disk is the limit (README, "The two commands")
    shutil.rmtree(base, ignore_errors=True)


def test_the_installed_package_is_the_wheel_not_the_checkout(installed):
    py, _, work = installed
    r = _run(
        [
            str(py),
            "-c",
            "import dualarm, dualarm.paths as p; print(dualarm.__file__); "
            "print(p.MODELS); print(sorted(x.name for x in p.MODELS.glob('*.json')))",
        ],
        work,
    )
    assert r.returncode == 0, r.stderr
    file, models, names = r.stdout.splitlines()
    assert str(ROOT) not in file and "site-packages" in file
    assert "site-packages" in models
    assert "paper_rac.json" in names and "paper.json" in names


def test_version_and_module_entry_point(installed):
    py, script, work = installed
    a = _run([str(py), "-m", "dualarm", "--version"], work)
    b = _run([str(script), "--version"], work)
    assert a.returncode == b.returncode == 0
    assert a.stdout == b.stdout and a.stdout.startswith("dualarm 0.")


def test_shipped_scenario_by_name_from_an_unrelated_folder(installed):
    _, script, work = installed
    r = _run([str(script), "simulate", "paper_impedance", "-o", "trace.csv"], work)
    assert r.returncode == 0, r.stderr
    assert (work / "trace.csv").read_text().startswith("t [s],q[0] [rad]")


def test_the_readme_s_validate_paper_runs_as_written_from_an_unrelated_folder(installed):
    """The README's ``python -m dualarm validate --suite paper`` (section Install), with the
    wheel's ``python`` first on PATH, as a user of the installed package runs it."""
    py, _, work = installed
    (cmd,) = [c for c in readme_commands() if c.startswith("python -m dualarm validate")]
    assert cmd == "python -m dualarm validate --suite paper"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{py.parent}{os.pathsep}{env['PATH']}"
    r = subprocess.run(
        ["bash", "-c", cmd], cwd=work, env=env, capture_output=True, text=True, timeout=900
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    doc = json.loads((work / "reports" / "paper" / "report.json").read_text())
    assert doc["summary"]["verdict"] == "pass" and doc["summary"]["gate"]["fail"] == 0
    assert (work / "reports" / "paper" / "report.html").is_file()


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler (cc) on this machine")
def test_a_compiled_controller_builds_against_the_installed_header(installed):
    # the header ships with the package (dualarm.include_dir()): a user of the wheel compiles
    # the C example against it and runs it from an unrelated folder
    py, script, work = installed
    r = _run([str(py), "-c", "import dualarm; print(dualarm.include_dir())"], work)
    assert r.returncode == 0, r.stderr
    inc = r.stdout.strip()
    assert str(ROOT) not in inc and (Path(inc) / "dualarm_controller.h").is_file()
    lib = work / "libpd.so"
    src = ROOT / "examples" / "c_controller" / "pd_controller.c"
    cc = ["cc", "-std=c11", "-O2", "-shared", "-fPIC", f"-I{inc}", str(src), "-o", str(lib), "-lm"]
    assert _run(cc, work).returncode == 0
    r = _run([str(script), "simulate", "paper_rac", "--controller", str(lib), "-o", "t.npz"], work)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "paper_rac on rust: 4000 steps" in r.stdout
