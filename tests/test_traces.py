"""Traces that describe themselves: one name per field in Rust, Python, .npz and CSV."""

import json
import subprocess
import sys

import numpy as np
import pytest

import dualarm
from dualarm.cli import main
from dualarm.outputs import trace

from .conftest import MODELS, ROOT


@pytest.fixture(scope="module")
def rust_trace():
    return dualarm.simulate(MODELS / "paper_rac.json")


@pytest.mark.unit
def test_the_python_dict_has_exactly_the_rust_fields_in_order(rust_trace):
    names = [f["name"] for f in dualarm.TRACE_FIELDS]
    assert rust_trace.fields == names
    assert names[:3] == ["t", "q", "qd"] and "V_I" in names and "F" in names
    assert rust_trace.units("phi") == ["m", "m", "rad"]
    assert rust_trace.units("tau") == ["N m"] * 6


@pytest.mark.unit
@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_both_formats_read_back_bit_for_bit(rust_trace, tmp_path, suffix):
    p = tmp_path / f"t{suffix}"
    trace.save(p, rust_trace)
    back = trace.load(p)
    for k in rust_trace.fields:
        np.testing.assert_array_equal(back[k], rust_trace[k], err_msg=k)


@pytest.mark.unit
def test_npz_carries_names_units_and_meaning(rust_trace, tmp_path):
    p = tmp_path / "t.npz"
    trace.save(p, rust_trace)
    with np.load(p) as z:
        meta = json.loads(str(z["__fields__"]))
    by = {f["name"]: f for f in meta["fields"]}
    assert by["phi"]["units"] == ["m", "m", "rad"]
    assert by["q"]["columns"] == [f"q[{k}]" for k in range(6)]
    assert meta["scenario"] == "paper_rac" and by["V_I"]["doc"]


@pytest.mark.e2e
def test_rust_example_csv_has_the_same_columns_and_values(rust_trace, tmp_path):
    out = tmp_path / "rust.csv"
    r = subprocess.run(
        [
            "cargo",
            "run",
            "--release",
            "-q",
            "-p",
            "dualarm-core",
            "--example",
            "paper",
            "--",
            str(MODELS / "paper_rac.json"),
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    py = tmp_path / "py.csv"
    trace.save(py, rust_trace)
    assert out.read_text().splitlines()[0] == py.read_text().splitlines()[0]
    a, b = trace.load(out), trace.load(py)
    for k in rust_trace.fields:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.unit
def test_simulate_picks_the_format_from_the_extension(tmp_path, capsys):
    scen = str(MODELS / "paper_rac.json")
    assert main(["simulate", scen, "-o", str(tmp_path / "t.csv")]) == 0
    assert (tmp_path / "t.csv").read_text().startswith("t [s],q[0] [rad]")
    assert main(["simulate", scen, "-o", str(tmp_path / "t.txt")]) == 2
    err = capsys.readouterr().err
    assert "t.txt" in err and "unknown trace format '.txt'" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.csv"]


@pytest.mark.unit
def test_to_dataframe_names_columns_and_units(rust_trace):
    pd = pytest.importorskip("pandas")
    df = rust_trace.to_dataframe()
    assert isinstance(df, pd.DataFrame) and "V_I[0]" in df.columns
    assert df.attrs["units"]["phi[2]"] == "rad"


@pytest.mark.unit
def test_to_dataframe_without_pandas_names_it(rust_trace, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match="pip install pandas"):
        rust_trace.to_dataframe()


@pytest.mark.unit
def test_docs_traces_md_is_generated_from_the_field_table():
    text = (ROOT / "docs" / "traces.md").read_text()
    assert text == trace.markdown(), (
        "regenerate: python -c 'import dualarm.outputs.trace as t; ...'"
    )
    for f in dualarm.TRACE_FIELDS:
        assert f"| `{f['name']}` |" in text


@pytest.mark.e2e
def test_contact_events_survive_the_npz(tmp_path):
    """A contact run's slips and separations are kept in the file, so `dualarm report` shades
    them again on re-render."""
    from dualarm.reference.mujoco_plant import run_mujoco

    # one physics step per period leaves the contact's tangential dynamics unresolved: the
    # impedance grasp slips and the run stops at 2.3 s
    tr = run_mujoco(MODELS / "paper_impedance.json", "contact", substeps=1)
    assert isinstance(tr, dualarm.Trace) and tr["events"] and tr.failure
    p = tmp_path / "c.npz"
    trace.save(p, tr)
    assert trace.load(p)["events"] == tr["events"]


@pytest.mark.unit
def test_a_quantity_has_one_name_in_both_dimensions():
    """The 3-D traces named the hands' wrenches, the internal wrench, its setpoint and the pose
    error ``wrench``, ``v_i``, ``v_id``, ``pose_error``: the planar names now, from the two
    field tables of the core."""
    planar = {f["name"] for f in trace.TRACE_FIELDS}
    spatial = {f["name"] for f in trace.SPATIAL_FIELDS}
    shared = {"t", "q", "qd", "tau", "F", "V_I", "V_Id", "e", "n_dot", "n_dot_d", "w", "fallback"}
    assert shared <= planar & spatial
    assert not spatial & set(trace.SPATIAL_RENAMED)


@pytest.mark.unit
def test_a_3d_trace_written_with_the_earlier_names_loads_under_the_new_ones(tmp_path):
    rows = 3
    arrays = {f["name"]: np.zeros((rows, 2)) for f in trace.SPATIAL_FIELDS}
    for was, now in trace.SPATIAL_RENAMED.items():
        arrays[was] = np.full((rows, 2), 7.0)
        del arrays[now]
    f = tmp_path / "old.npz"
    np.savez(f, **arrays)
    tr = trace.load(f)
    assert all((tr[now] == 7.0).all() for now in trace.SPATIAL_RENAMED.values())
    assert not set(trace.SPATIAL_RENAMED) & set(tr)
