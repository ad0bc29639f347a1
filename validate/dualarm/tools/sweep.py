"""``dualarm sweep``: the fidelity checks across the parameter space, not only at one scenario.

Each sample perturbs a base scenario within the ranges of ``sweep_ranges.json`` (link masses
and lengths, object mass, ``K_stiff``, ``D_stiff``, pad mass, ``delta_0``, trajectory amplitude
and duration, ``V_Id``, every controller gain) and runs every level of ``dualarm validate`` on
it (L1, L2, L3 against MuJoCo pads with the floor budgets, L4 with ``L4.default``, or
``L4.default_rigid`` for a rigid-grasp model), so a sample
it rates "pass" passes ``dualarm validate --scenario worst_NN.json --variant pads``. Samples run in
parallel processes (or on a Dask cluster with ``--scheduler tcp://HOST:PORT``); sample ``i``
draws its parameters from ``numpy.random.default_rng([seed, i])``, so the results are the same
for a given seed whatever ``--jobs`` or scheduler. Ctrl-C stops cleanly and the finished
samples are still aggregated and written.

Output (``reports/sweep/`` by default, written atomically): ``sweep.json`` (every sample's
parameters, checks and verdict, pass rate per check, the gate), ``report.html`` (the gate,
pass rates, the worst samples, histograms of each L3 difference against its own budget),
``histograms.png`` (when a finished sample has L3 checks) and ``worst_NN.json``: each worst
sample as a standalone scenario file, reproducible alone with
``dualarm validate --scenario worst_NN.json --variant pads``.
"""

from __future__ import annotations

import base64
import copy
import html
import json
import math
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from dualarm.gate.checks import ratio
from dualarm.outputs.output_schemas import SWEEP_ID as SCHEMA
from dualarm.paths import RANGES_FILE, RANGES_RIGID_FILE, display_path
from dualarm.workers import run_tasks

#: Most samples one sweep runs (every sample's checks stay in memory and in sweep.json).
MAX_SAMPLES = 10000


def check_samples(n: int) -> int:
    """``--samples`` of a sweep of either dimension: ``n`` if in ``1..MAX_SAMPLES``, else a
    :class:`ValueError` naming the range (exit 2)."""
    if not (1 <= n <= MAX_SAMPLES):
        raise ValueError(f"--samples = {n}: need 1 <= samples <= {MAX_SAMPLES}")
    return n


def load_ranges(path: Path = RANGES_FILE) -> dict[str, Any]:
    """The perturbation ranges; an unknown key or a wrong type is a
    :class:`dualarm.ValidationError` naming the file, the key and the nearest valid key."""
    from dualarm.inputs import read_json
    from dualarm.schemas import SWEEP_RANGES, check

    doc = read_json(Path(path), "sweep ranges file")
    check(doc, SWEEP_RANGES, str(path))
    result: dict[str, Any] = doc
    return result


def default_ranges_file(model: dict[str, Any]) -> Path:
    """The ranges a sweep of a base model (its JSON document) uses without ``--ranges``:
    ``sweep_ranges_rigid.json`` for the rigid grasp, ``sweep_ranges.json`` otherwise."""
    import json

    from dualarm._core import model_from_json

    rigid = model_from_json(json.dumps(model), "base model").object.rigid
    return RANGES_RIGID_FILE if rigid else RANGES_FILE


def _uniform(rng: np.random.Generator, lo_hi: Sequence[float]) -> float:
    return float(rng.uniform(lo_hi[0], lo_hi[1]))


def _log_uniform(rng: np.random.Generator, lo_hi: Sequence[float]) -> float:
    return float(math.exp(rng.uniform(math.log(lo_hi[0]), math.log(lo_hi[1]))))


def sample_documents(
    base_scenario: dict[str, Any],
    base_model: dict[str, Any],
    ranges: dict[str, Any],
    seed: int,
    index: int,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Sample ``index``: the perturbed scenario document (model inline) and its parameters."""
    rng = np.random.default_rng([seed, index])
    model = copy.deepcopy(base_model)
    scen = copy.deepcopy(base_scenario)
    params: dict[str, Any] = {}
    for i, arm in enumerate(model["arms"]):
        fm = [_uniform(rng, ranges["link_mass"]) for _ in arm["masses"]]
        fl = [_uniform(rng, ranges["link_length"]) for _ in arm["lengths"]]
        arm["masses"] = [m * f for m, f in zip(arm["masses"], fm, strict=True)]
        arm["lengths"] = [x * f for x, f in zip(arm["lengths"], fl, strict=True)]
        arm.pop("inertias", None)  # uniform bars of the new mass and length
        params[f"arm{i + 1}_mass_factors"] = fm
        params[f"arm{i + 1}_length_factors"] = fl
    fo = _uniform(rng, ranges["object_mass"])
    model["object"]["mass"] *= fo
    params["object_mass_factor"] = fo
    fk = _log_uniform(rng, ranges["K_stiff"])
    model["contact"]["K_stiff"] *= fk
    params["K_stiff_factor"] = fk
    for key, where in (("D_stiff", "contact"), ("pad_mass", "contact"), ("delta_0", "grasp")):
        if key in ranges:
            f = _log_uniform(rng, ranges[key])
            model[where][key] *= f
            params[f"{key}_factor"] = f
    start = np.array(model["grasp"]["object_pose"])
    amp = _uniform(rng, ranges["amplitude"])
    dur = _uniform(rng, ranges["duration"])
    traj = scen["trajectory"]
    if "waypoints" in traj:  # every pose's move scaled by amp, the times to last at dur
        t0 = float(traj.get("start", 0.0))
        span = float(traj["waypoints"][-1]["t"]) - t0
        for w in traj["waypoints"]:
            w["pose"] = [float(g) for g in start + amp * (np.array(w["pose"]) - start)]
            w["t"] = t0 + (float(w["t"]) - t0) * dur / span
    else:
        goal = start + amp * (np.array(traj["goal"]) - start)
        traj["goal"] = [float(g) for g in goal]
        traj["duration"] = dur
    params["amplitude"] = amp
    params["duration_s"] = dur
    vid = _uniform(rng, ranges["V_Id"])
    # the compression setpoint is drawn; a rigid grasp's shear and bending scale with it
    base_vid = [float(x) for x in base_scenario["force"]["V_Id"]]
    scen["force"]["V_Id"] = [vid] + [x * vid / base_vid[0] for x in base_vid[1:]]
    params["V_Id"] = vid
    gains = scen["controller"].get("gains", {})
    gf = {}
    for key in sorted(gains):
        f = _uniform(rng, ranges["gains"])
        gains[key] = gains[key] * f
        gf[key] = f
    params["gain_factors"] = gf
    scen["name"] = f"{base_scenario['name']}_sweep{seed}_{index:04d}"
    scen["description"] = (
        f"Sample {index} of `dualarm sweep` (seed {seed}) around "
        f"{base_scenario['name']}: {json.dumps(params)}"
    )
    model["name"] = f"{base_model['name']}_sweep{seed}_{index:04d}"
    scen["model"] = model
    return scen, params


def run_sample(task: tuple[Any, ...]) -> dict[str, Any]:
    """Run one sample (a worker function: plain data in, plain data out): every level of
    ``dualarm validate`` (L1 and L2 on its model, L3 and L4 on MuJoCo pads) with the budgets of
    ``tolerances.json`` (``L4.default`` or, rigid grasp, ``L4.default_rigid``)."""
    base_scenario, base_model, ranges, seed, index, tolerances, controller_spec = task
    import dualarm
    from dualarm.suite import scenario_checks

    doc, params = sample_documents(base_scenario, base_model, ranges, seed, index)
    out = {
        "index": index,
        "name": doc["name"],
        "params": params,
        "scenario": doc,
        "checks": [],
        "l3": {},
        "failure": None,
    }
    t0 = time.perf_counter()
    try:
        s = dualarm.scenario_from_json(json.dumps(doc), f"<sweep sample {index}>")
        from dualarm.isolation import factory

        controller = factory(*controller_spec)
        checks, traces = scenario_checks(s, ["pads"], tolerances, 1.0, controller=controller)
        out["checks"] = [c.to_json() for c in checks]
        out["l3"] = {c.name: c.value for c in checks if c.level == "L3"}
        fails = [tr.get("failure") for tr in traces.values() if tr.get("failure")]
        out["failure"] = fails[0] if fails else None
    except Exception as e:  # a sample that cannot run is a named failure, not a crash
        out["failure"] = f"{type(e).__name__}: {e}"
    out["wall_s"] = time.perf_counter() - t0
    return out


def run(
    base_file: Path,
    samples: int,
    seed: int,
    jobs: int = 1,
    scheduler: str | None = None,
    ranges: dict[str, Any] | None = None,
    progress: Progress | None = None,
    max_fail_rate: float = 0.0,
    controller: str | None = None,
    threads: int = 1,
    only: int | None = None,
    in_process: bool = False,
) -> dict[str, Any]:
    """Run the sweep; returns the aggregate document (also on Ctrl-C, with the finished
    samples and ``interrupted: true``). Samples run in ``jobs`` worker processes, or with
    ``threads`` > 1 in that many threads of this process (the native loop releases the GIL),
    or on the Dask ``scheduler``; the per-sample results are the same whichever (tested).
    ``progress`` (a :class:`Progress`) sees every sample
    as it finishes; ``max_fail_rate`` is the gate's threshold (:func:`aggregate`);
    ``controller`` (``module:Class``, loaded in each worker) runs your controller on every
    sample instead of the scenario's (``in_process``: a compiled library loaded in each
    worker, no host); ``only``: sample ``only`` of the sweep of ``seed``
    alone (:func:`indices`)."""
    from dualarm.gate.checks import load_tolerances

    progress = progress or Progress(samples, enabled=False)
    base_file = Path(base_file)
    from dualarm.inputs import read_json

    base_scenario = read_json(base_file, "scenario file")
    model_ref = base_scenario["model"]
    base_model = (
        model_ref
        if isinstance(model_ref, dict)
        else read_json(base_file.parent / model_ref, "model file")
    )
    ranges = ranges or load_ranges(default_ranges_file(base_model))
    tol = load_tolerances()
    tasks = [(base_scenario, base_model, ranges, seed, i, tol, (controller, in_process))
             for i in indices(samples, only)]  # fmt: skip
    t0 = time.perf_counter()
    ordered, interrupted = run_samples(run_sample, tasks, progress, jobs, threads, scheduler)
    doc = aggregate(
        ordered,
        base_file,
        samples,
        seed,
        jobs,
        scheduler,
        interrupted,
        time.perf_counter() - t0,
        max_fail_rate,
        only=only,
    )
    doc["controller"] = controller or "scenario"
    doc["threads"] = int(threads)
    return doc


def indices(samples: int, only: int | None = None) -> list[int]:
    """The indices of a sweep's samples: ``0 .. samples - 1``, or ``[only]`` (``--sample``:
    sample ``only`` alone, its parameters drawn from ``[seed, only]`` as in the whole sweep)."""
    return list(range(samples)) if only is None else [only]


def run_samples(
    worker: Any,
    tasks: Iterable[Any],
    progress: Progress,
    jobs: int = 1,
    threads: int = 1,
    scheduler: str | None = None,
) -> tuple[list[dict[str, Any]], bool]:
    """Run ``worker`` on every task of a sweep of either dimension (:func:`run_tasks`: ``jobs``
    processes, ``threads`` threads or the Dask ``scheduler``), each finished sample counted by
    ``progress``: the finished samples in index order, and whether Ctrl-C ended it."""
    results: dict[int, dict[str, Any]] = {}
    interrupted = False

    def keep(r: dict[str, Any]) -> None:
        results[r["index"]] = r
        progress.sample(r)

    try:
        run_tasks(worker, tasks, keep, jobs=jobs, threads=threads, scheduler=scheduler,
                  say=progress.say)  # fmt: skip
    except KeyboardInterrupt:
        interrupted = True
        progress.say(f"[sweep] interrupted: keeping {len(results)} finished samples")
    finally:
        progress.close()
    return [results[i] for i in sorted(results)], interrupted


def finish(doc: dict[str, Any], out: Path) -> int:
    """The end of a sweep of either dimension: ``doc`` written to ``out`` (:func:`write`;
    nothing when no sample finished, so an earlier report stays as it was), the summary
    printed; the exit code: 130 interrupted, 1 the gate failed, else 0."""
    if doc["interrupted"] and doc["samples_done"] == 0:
        # nothing finished: an earlier report in --out stays as it was (never an emptier one)
        print(
            f"INTERRUPTED: 0/{doc['samples_requested']} samples finished; nothing written, "
            f"{out} left as it was; no verdict"
        )
        return 130
    from dualarm.workers import deferred_signals

    with deferred_signals():  # Ctrl-C while writing: the finished samples are written first
        write(doc, out)
    print_summary(doc)
    print(f"report: {out / 'report.html'}")
    if doc["interrupted"]:
        v = doc["verdicts"]
        print(
            f"INTERRUPTED: {doc['samples_done']}/{doc['samples_requested']} samples written "
            f"({v['pass']} pass, {v['warn']} warn, {v['fail']} fail); no verdict"
        )
        return 130
    return 1 if doc["gate"] == "fail" else 0


def sample_verdict(r: dict[str, Any]) -> str:
    """A sample's verdict, as ``dualarm validate`` would give it: ``fail`` when a gating
    check fails or the sample could not run at all, ``warn`` when a gating check warns,
    else ``pass`` (realism checks never count)."""
    if not r["checks"]:
        return "fail"
    sev = {c["severity"] for c in r["checks"] if c["gate"]}
    return "fail" if "fail" in sev else "warn" if "warn" in sev else "pass"


class Progress:
    """The sweep's progress bar (tqdm, on stderr): samples done, rate, ETA and the live
    pass/warn/fail counts of the sample verdicts; messages print above the bar. Disabled, it
    counts silently."""

    def __init__(self, total: int, enabled: bool = True, file: TextIO | None = None) -> None:
        from tqdm import tqdm

        self.counts = {k: 0 for k in ("pass", "warn", "fail")}
        self.enabled = enabled
        self.file = file or sys.stderr
        self.bar = tqdm(
            total=total,
            unit="sample",
            file=self.file,
            disable=not enabled,
            dynamic_ncols=True,
            mininterval=0.5,
            desc="sweep",
        )

    def sample(self, r: dict[str, Any]) -> None:
        """Count one finished sample."""
        self.counts[sample_verdict(r)] += 1
        self.bar.set_postfix(self.counts, refresh=False)
        self.bar.update(1)

    def say(self, msg: str) -> None:
        """Print a message above the bar."""
        if self.enabled:
            self.bar.write(msg, file=self.file)

    def close(self) -> None:
        """End the bar (idempotent)."""
        self.bar.close()


def aggregate(
    results: list[dict[str, Any]],
    base_file: Path,
    samples: int,
    seed: int,
    jobs: int,
    scheduler: str | None,
    interrupted: bool,
    wall: float,
    max_fail_rate: float = 0.0,
    strict: bool = False,
    only: int | None = None,
) -> dict[str, Any]:
    """Pass rate per check, the verdict of every sample, worst samples, the summary document.
    The sweep's gate (``gate``): ``fail`` when the fraction of finished samples whose verdict
    is ``fail`` (:func:`sample_verdict`) exceeds ``max_fail_rate``; ``strict`` (a 3-D sweep:
    every sample is a correct model, so a warning too is a false alarm): when any sample's
    verdict is not ``pass``. ``only``: the sweep ran sample ``only`` alone (``--sample``),
    recorded as ``sample``."""
    names: dict[str, list[str]] = {}
    for r in results:
        for c in r["checks"]:
            names.setdefault(c["name"], []).append(c["severity"])

    def rate(sev: list[str]) -> dict[str, Any]:
        # fractions of the samples the check applied to; "na": how many it did not apply to
        n = len(sev) - sev.count("na")
        out = {k: (sev.count(k) / n if n else 0.0) for k in ("pass", "warn", "fail")}
        return {**out, "n": n, "na": sev.count("na")}

    rates = {n: rate(sev) for n, sev in names.items()}
    failed_runs = [r for r in results if not r["checks"]]

    def score(r: dict[str, Any]) -> float:
        if not r["checks"]:
            return math.inf
        used = [(c["severity"], ratio(c)) for c in r["checks"] if c["gate"]]
        if any(sev == "fail" and not math.isfinite(x) for sev, x in used):
            return math.inf
        return max((x for _, x in used if math.isfinite(x)), default=0.0)

    worst = sorted(results, key=score, reverse=True)[:5]
    verdicts = {k: 0 for k in ("pass", "warn", "fail")}
    for r in results:
        verdicts[sample_verdict(r)] += 1
    bad = verdicts["fail"] + (verdicts["warn"] if strict else 0)
    fail_rate = bad / len(results) if results else 0.0
    return {
        "schema": SCHEMA,
        # an interrupted sweep has no verdict: its samples are kept, its gate is not claimed
        "gate": "interrupted" if interrupted else ("fail" if fail_rate > max_fail_rate else "pass"),
        "verdicts": verdicts,
        "fail_rate": fail_rate,
        "max_fail_rate": max_fail_rate,
        "base": display_path(base_file),
        "seed": seed,
        "samples_requested": samples,
        "samples_done": len(results),
        "interrupted": interrupted,
        "jobs": jobs,
        "scheduler": scheduler,
        "wall_s": wall,
        "pass_rate": rates,
        "samples_failed_to_run": [
            {"index": r["index"], "failure": r["failure"]} for r in failed_runs
        ],
        "worst": [
            {
                "index": r["index"],
                "name": r["name"],
                "score": score(r) if math.isfinite(score(r)) else None,
                "params": r["params"],
                "failure": r["failure"],
            }
            for r in worst
        ],
        "results": results,
        **({} if only is None else {"sample": only}),
    }


def pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend. The sweep command calls it before the samples
    run: the import takes 1.5-3 s on a loaded machine, and an interrupted sweep draws its
    figure on its way out, where those seconds would count against the prompt stop."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def histograms_png(doc: dict[str, Any], path: Path) -> bool:
    """Histograms over the samples of each L3 check's value / budget, each sample against its
    own budget (the budgets come from each sample's measured floor, so one budget line for all
    would mislead): 1 is the budget (pass below), 2 the fail line. Draws nothing and returns
    False when no finished sample has an L3 check (an interrupted sweep before its first)."""
    from matplotlib.ticker import LogLocator

    plt = pyplot()

    ratios: dict[str, list[float]] = {}
    for r in doc["results"]:
        for c in r["checks"]:
            if c["level"] == "L3" and "run completed" not in c["name"]:
                ratios.setdefault(c["name"], []).append(ratio(c))
    keys = sorted(ratios)
    if not keys:
        return False
    n = len(keys)
    # a fixed layout and no minor ticks: tight_layout and the log axes' minor ticks took 5 of
    # the 6 s this figure cost, and an interrupted sweep draws it on its way out
    fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.2), dpi=90, squeeze=False)
    fig.subplots_adjust(left=0.9 / (4 * n), right=1 - 0.2 / (4 * n), bottom=0.17, top=0.8,
                        wspace=0.25)  # fmt: skip
    for ax, k in zip(axes[0], keys, strict=False):
        vals = np.array(ratios[k], dtype=float)
        vals = vals[np.isfinite(vals) & (vals > 0)]
        if vals.size:
            lo, hi = min(vals.min(), 0.5), max(vals.max(), 2.5)
            ax.hist(vals, bins=np.logspace(np.log10(lo), np.log10(hi), 24), color="tab:blue")
            ax.set_xscale("log")
            ax.xaxis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
        ax.axvline(1.0, color="orange", ls="--", label="budget (warn above)")
        ax.axvline(2.0, color="red", ls="--", label="fail above")
        ax.set_title(k.replace("L3 pads ", ""), fontsize=9)
        ax.set_xlabel("value / its budget [1]")
    axes[0][0].set_ylabel("samples")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(
        f"L3 over {doc['samples_done']} samples (seed {doc['seed']}): each difference against "
        "its own budget (from its sample's measured floor)"
    )
    fig.savefig(path)
    plt.close(fig)
    return True


def render_html(doc: dict[str, Any], png: Path) -> str:
    """The sweep's self-contained HTML."""
    rows = "".join(
        f"<tr><td>{html.escape(n)}</td><td>{r['pass'] * 100:.1f}%</td><td>{r['warn'] * 100:.1f}%"
        f"</td><td>{r['fail'] * 100:.1f}%</td><td>{r['n']}</td></tr>"
        for n, r in sorted(doc["pass_rate"].items(), key=lambda kv: kv[1]["pass"])
    )
    worst = "".join(
        f"<tr><td>{w['index']}</td><td>{_score(w)}</td>"
        f"<td>{'' if 'levels' in doc else f'worst_{k + 1:02d}.json'}</td>"
        f"<td>{html.escape(str(w['failure'] or ''))}</td>"
        f"<td><code>{html.escape(json.dumps(w['params']))}</code></td></tr>"
        for k, w in enumerate(doc["worst"])
    )
    img = (
        f'<img style="max-width:100%" src="data:image/png;base64,'
        f'{base64.b64encode(png.read_bytes()).decode()}"/>'
        if png.exists()
        else "<p>No finished sample has an L3 check: nothing to draw.</p>"
    )
    state = " (interrupted)" if doc["interrupted"] else ""
    if "levels" in doc:  # a 3-D sweep
        checks = (f"Checks: {', '.join(doc['levels'])} of the 3-D scenario (L2 both plants free "
                  "from a moving start; L3 and L4 in closed loop, budgets from each run's floor); "
                  "a sample that fails or warns is a false alarm on a correct model.")  # fmt: skip
        again = (
            "Each sample's changes (its parameters below) live in the models it ran, not in a "
            "file: <code>dualarm sweep</code> with the same seed runs it again."
        )
    else:
        checks = ("Checks: every level (L1, L2, L3 against MuJoCo pads with budgets from each "
                  "run's floor, L4 with L4.default, or L4.default_rigid for a rigid-grasp "
                  "model).")  # fmt: skip
        again = ("Reproduce one alone: <code>dualarm validate --scenario worst_01.json "
                 "--variant pads</code>.")  # fmt: skip
    return f"""<!DOCTYPE html><html><head><meta charset="utf-8"><title>dualarm sweep</title>
<style>body{{font-family:sans-serif;margin:1.5em}}table{{border-collapse:collapse;font-size:13px}}
td,th{{border:1px solid #ccc;padding:3px 6px}}th{{background:#eee}}code{{font-size:11px}}</style>
</head><body><h1>dualarm sweep{state}: <span style="color:{
        {"fail": "#b22222", "pass": "#1b7f3b"}.get(doc["gate"], "#b8860b")
    }">{doc["gate"].upper()}</span></h1>
<p>Samples: {doc["verdicts"]["pass"]} pass, {doc["verdicts"]["warn"]} warn,
{doc["verdicts"]["fail"]} fail (a sample fails when one of its gating checks fails); fail rate
{doc["fail_rate"] * 100:.1f} %, allowed {doc["max_fail_rate"] * 100:.1f} %.</p>
<p>{doc["samples_done"]} of {doc["samples_requested"]} samples around
{html.escape(doc["base"])}, seed {doc["seed"]}, {doc["wall_s"]:.1f} s wall
({doc["jobs"]} jobs{", scheduler " + html.escape(doc["scheduler"]) if doc["scheduler"] else ""}).
{checks}</p>
<h2>Pass rate per check (lowest first)</h2><table><tr><th>check</th><th>pass</th><th>warn</th>
<th>fail</th><th>n</th></tr>{rows}</table>
<h2>Worst samples</h2><p>Score: the largest value/budget ratio over the sample's checks.
{again}</p>
<table><tr><th>sample</th><th>score</th><th>file</th><th>stopped</th><th>parameters</th></tr>
{worst}</table><h2>L3: each difference against its own budget</h2>{img}</body></html>
"""


def write(doc: dict[str, Any], out_dir: Path) -> Path:
    """Write sweep.json, histograms.png, report.html and the worst samples' scenario files,
    through a temporary directory renamed into place."""
    from dualarm.outputs.staging import staged_dir

    out_dir = Path(out_dir)
    with staged_dir(out_dir, "sweep") as tmp:
        by_index = {r["index"]: r for r in doc["results"]}
        for k, w in enumerate(doc["worst"]):
            scenario = by_index[w["index"]]["scenario"]
            if scenario is not None:  # a 3-D sample's changes are in its params, not a file
                (tmp / f"worst_{k + 1:02d}.json").write_text(json.dumps(scenario, indent=2) + "\n")
        (tmp / "sweep.json").write_text(json.dumps(doc, indent=1))
        histograms_png(doc, tmp / "histograms.png")
        (tmp / "report.html").write_text(render_html(doc, tmp / "histograms.png"))
    return out_dir


def _score(w: dict[str, Any]) -> str:
    return "did not complete" if w["score"] is None else f"{w['score']:.3g}"


def print_summary(doc: dict[str, Any], out: TextIO | None = None) -> None:
    """Pass rates and the worst samples, one screen."""
    out = out or sys.stdout
    v = doc["verdicts"]
    print(
        f"{doc['samples_done']}/{doc['samples_requested']} samples in {doc['wall_s']:.1f} s"
        + (" (interrupted)" if doc["interrupted"] else "")
        + f": {v['pass']} pass, {v['warn']} warn, {v['fail']} fail; fail rate "
        f"{doc['fail_rate'] * 100:.1f} % vs "
        + (
            "0 % (3-D: a warning counts)"
            if "levels" in doc
            else f"--max-fail-rate {doc['max_fail_rate'] * 100:.1f} %"
        )  # fmt: skip
        + f": {doc['gate'].upper()}",
        file=out,
    )
    width = max([40, *(len(n) for n in doc["pass_rate"])])
    for n, r in sorted(doc["pass_rate"].items(), key=lambda kv: kv[1]["pass"]):
        na = f"  not applicable in {r['na']}" if r.get("na") else ""
        print(
            f"  {n:<{width}} pass {r['pass'] * 100:5.1f}%  fail {r['fail'] * 100:5.1f}%{na}",
            file=out,
        )
    for k, w in enumerate(doc["worst"]):
        where = "worst" if "levels" in doc else f"worst_{k + 1:02d}.json:"  # 3-D: no file
        print(
            f"  {where} sample {w['index']}, score {_score(w)}"
            + (f", {w['failure']}" if w["failure"] else ""),
            file=out,
        )
    bad = [r["index"] for r in doc["results"] if sample_verdict(r) != "pass"]
    if bad and "sample" not in doc:  # how to run one alone (a 3-D sample has no file)
        print(
            f"  re-run one: dualarm sweep {doc['base']} --seed {doc['seed']} --sample {bad[0]}"
            + ("".join(f" --levels {x.lower()}" for x in doc["levels"][:1])
               if len(doc.get("levels", ())) == 1 else ""),
            file=out,
        )  # fmt: skip
