"""The README's commands and its Python example, run as written (in a scratch folder that looks
like the repository: `models/`, `examples/`, the Cargo workspace linked in)."""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import ROOT

README = (ROOT / "README.md").read_text()
#: Lines not run here, and where they are covered.
NOT_HERE = {
    "make ": "the README's two commands are what CI runs (.ci/run)",
    "pip install": "tests/test_install.py builds and installs the wheel",
    "cargo install": "fuzzing is documented, not in CI",
    "cd fuzz": "fuzzing is documented, not in CI",
}


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", README, flags=re.S | re.M)


def _commands() -> list[str]:
    out = []
    for block in _blocks("sh"):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("  #", 1)[0].strip()
            if line and not any(line.startswith(k) for k in NOT_HERE):
                out.append(line)
    return out


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    d = tmp_path_factory.mktemp("readme")
    for name in (
        "models",
        "examples",
        "Cargo.toml",
        "Cargo.lock",
        "rust_core",
        "bindings",
        "target",
    ):
        (d / name).symlink_to(ROOT / name)
    (d / "my_arms.xml").write_text((ROOT / "mjcf" / "paper_pads.xml").read_text())
    return d


@pytest.mark.unit
def test_the_readme_has_commands_to_run():
    cmds = _commands()
    assert any(c.startswith("dualarm validate") for c in cmds) and len(cmds) >= 8


@pytest.mark.e2e
@pytest.mark.parametrize("cmd", _commands())
def test_readme_command_runs_as_written(cmd, scratch):
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env['PATH']}"
    env["GITHUB_STEP_SUMMARY"] = str(scratch / "step_summary.md")
    r = subprocess.run(
        ["bash", "-c", cmd], cwd=scratch, env=env, capture_output=True, text=True, timeout=900
    )
    assert r.returncode == 0, f"{cmd}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    for word in shlex.split(cmd):
        if word.endswith((".csv", ".npz", ".xml")) and word != "my_arms.xml":
            assert (scratch / word).is_file(), word


@pytest.mark.e2e
def test_readme_python_example_runs_as_written(scratch):
    (code,) = [b for b in _blocks("python") if "dualarm.simulate" in b]
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=scratch, capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert (scratch / "trace.csv").read_text().startswith("t [s],")
