"""The project's own documents say what the code does: the MJCF naming scheme names every
element the generator writes, and the Makefile says what it is doing on a fresh machine."""

import re
import subprocess

import pytest

import dualarm
from dualarm.reference import mjcf

from .conftest import MODELS, ROOT

pytestmark = pytest.mark.unit


def _pattern(name: str) -> str:
    """``arm2_link3_geom`` -> ``arm{i}_link{k}_geom``, ``pad1_force`` -> ``pad{i}_force``."""
    name = re.sub(r"^arm\d", "arm{i}", name)
    name = re.sub(r"^(pad|grip|touch)\d", r"\1{i}", name)
    return re.sub(r"(_j|_m|_link)\d+", r"\1{k}", name)


@pytest.mark.parametrize("variant", mjcf.VARIANTS)
def test_docs_mjcf_names_every_generated_element(variant):
    doc = (ROOT / "docs" / "mjcf.md").read_text()
    xml = mjcf.build(dualarm.load_model(MODELS / "paper.json"), variant)
    names = set(re.findall(r'name="([^"]+)"', xml)) - {"paper"}
    assert len(names) > 20
    missing = sorted({_pattern(n) for n in names if f"`{_pattern(n)}`" not in doc})
    assert not missing, f"docs/mjcf.md does not name {missing}"


def test_make_says_it_is_building_on_a_fresh_machine(tmp_path):
    venv = tmp_path / "fresh" / ".venv"
    r = subprocess.run(
        ["make", "-n", f"VENV={venv}", f"{venv}/.installed"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert "[setup] creating" in r.stdout and "building the Rust extension" in r.stdout
    assert "Compiling" in r.stdout  # cargo's progress lines are let through


def test_the_readme_layout_names_every_source_file():
    # the folder map a newcomer reads first: every module of the core, the bindings and the
    # package, and every example, is named there (a file added without a line fails here)
    text = (ROOT / "README.md").read_text()
    i = text.index("pyproject.toml        maturin")
    block = text[text.rfind("```", 0, i) : text.index("```", i)]
    files = [
        *ROOT.glob("rust_core/src/**/*.rs"),
        *ROOT.glob("bindings/src/*.rs"),
        *ROOT.glob("bindings/csrc/*.c"),
        *ROOT.glob("validate/dualarm/**/*.py"),
        *ROOT.glob("validate/dualarm/**/*.json"),
        *ROOT.glob("examples/*.py"),
    ]
    assert len(files) > 60
    models = ROOT / "validate" / "dualarm" / "models"
    files = [f for f in files if models not in f.parents and f.name != "__init__.py"]
    missing = [str(f.relative_to(ROOT)) for f in files if f.name not in block]
    assert missing == [], missing
    # each layer package of the Python side is a line of its own, its modules on that line
    pkg = ROOT / "validate" / "dualarm"
    for sub in sorted(p for p in pkg.iterdir() if (p / "__init__.py").exists()):
        start = block.index(f"\n  {sub.name}/")
        end = re.compile(r"\n(  \S|\S)").search(block, start + 1)
        line = block[start : end.start() if end else None]
        mods = [m.name for m in sub.glob("*.py") if m.name != "__init__.py"]
        assert mods and [m for m in mods if m not in line] == [], sub.name
    # and the crate's own map names each of its modules
    lib = (ROOT / "rust_core" / "src" / "lib.rs").read_text()
    doc = "\n".join(line for line in lib.splitlines() if line.startswith("//!"))
    mods = re.findall(r"^pub mod (\w+);", lib, re.M)
    assert len(mods) > 15
    assert [m for m in mods if f"[`{m}`]" not in doc] == []


@pytest.mark.unit
def test_a_test_without_exactly_one_tier_is_refused(tmp_path):
    """The tier rule of tests/conftest.py fails the collection of an unmarked test and of a
    test with two tiers, naming each, and passes a test with one."""
    import shutil
    import sys

    d = tmp_path / "repo" / "tests"  # the conftest reads the README beside its folder
    d.mkdir(parents=True)
    (tmp_path / "repo" / "README.md").symlink_to(ROOT / "README.md")
    shutil.copy(ROOT / "tests" / "conftest.py", d / "conftest.py")
    (d / "test_x.py").write_text(
        "import pytest\n\n"
        "def test_unmarked(): pass\n\n"
        "@pytest.mark.unit\n@pytest.mark.e2e\ndef test_two(): pass\n\n"
        "@pytest.mark.unit\ndef test_one(): pass\n"
    )
    ini = ROOT / "pyproject.toml"
    argv = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-c", str(ini), str(d)]
    r = subprocess.run(argv, cwd=d, capture_output=True, text=True, timeout=120)
    assert r.returncode == 4, r.stdout + r.stderr  # pytest's usage error
    text = r.stdout + r.stderr
    assert "test_x.py::test_unmarked: no tier" in text
    assert "test_x.py::test_two: ['e2e', 'unit']" in text and "test_one" not in text
    (d / "test_x.py").write_text("import pytest\n\n@pytest.mark.unit\ndef test_one(): pass\n")
    r = subprocess.run(argv, cwd=d, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
