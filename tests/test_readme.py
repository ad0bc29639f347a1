"""The README's commands and its Python example, run as written (in a scratch folder that looks
like the repository: `models/`, `examples/`, the Cargo workspace linked in), each once: the
`--suite all` command's run is the session's one run of the paper and rigid suites, which the
harness and gate tests read too."""

import json
import re
import shlex
import subprocess
import sys

import pytest

from .conftest import README, SUITE_ALL, readme_commands, run_readme_command

#: Lines not run here, and where they are covered.
NOT_HERE = {
    "make ": "the README's two commands: CI runs `make test` (.ci/run), whose session runs "
    "`make validate`'s `dualarm validate --suite all` (tests/test_harness.py)",
    "pip install": "tests/test_install.py builds and installs the wheel",
    "python -m dualarm validate --suite paper": "tests/test_install.py runs it as written, from "
    "the installed wheel in an unrelated folder",
    "dualarm validate --suite rigid": "its runs are the rigid half of `--suite all` (run here); "
    "tests/test_harness.py shows `--suite rigid` selects exactly those scenarios",
    "cargo install": "fuzzing is documented, not in CI",
    "cd fuzz": "fuzzing is documented, not in CI",
}


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", README, flags=re.S | re.M)


def _commands() -> list[str]:
    return [c for c in readme_commands() if not any(c.startswith(k) for k in NOT_HERE)]


@pytest.mark.unit
def test_the_readme_has_commands_to_run():
    cmds = _commands()
    assert any(c.startswith("dualarm validate") for c in cmds) and len(cmds) >= 8
    assert SUITE_ALL in cmds


@pytest.mark.e2e
@pytest.mark.parametrize("cmd", _commands())
def test_readme_command_runs_as_written(cmd, readme_folder, request):
    if cmd == SUITE_ALL:  # run once per session by the fixture the harness tests share
        r = request.getfixturevalue("suite_all")
    else:
        r = run_readme_command(cmd, readme_folder)
    assert r["rc"] == 0, f"{cmd}\n{r['stdout'][-2000:]}\n{r['stderr'][-2000:]}"
    for word in shlex.split(cmd):
        if word.endswith((".csv", ".npz", ".xml")) and word != "my_arms.xml":
            assert (readme_folder / word).is_file(), word
    if "spatial_pd_controller.py:SpatialPD" in cmd:
        # a user's 3-D controller through the command (in a process of its own) passes the
        # gate; L4's null-motion claim is not one it makes
        words = shlex.split(cmd)
        report = readme_folder / words[words.index("--out") + 1] / "report.json"
        out = json.loads(report.read_text())
        assert out["controller"] == words[words.index("--controller") + 1]
        na = {c["name"]: c["na"] for c in out["checks"] if c["severity"] == "na"}
        assert "no claim of the paper's null motion" in na["L4 null motion raises w"], na


@pytest.mark.e2e
def test_readme_python_example_runs_as_written(readme_folder):
    (code,) = [b for b in _blocks("python") if "dualarm.simulate" in b]
    r = subprocess.run(
        [sys.executable, "-c", code], cwd=readme_folder, capture_output=True, text=True,
        timeout=600,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert (readme_folder / "trace.csv").read_text().startswith("t [s],")
