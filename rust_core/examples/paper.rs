//! Run a scenario on the Rust closed-chain plant without Python and write the trace as CSV.
//!
//! `cargo run --release -p dualarm-core --example paper -- models/paper_rac.json [out.csv]`
//!
//! Prints one summary line: final object position and angle error, final `V_I`, manipulability
//! at the start and end of each arm, and the failure if the run stopped early.

use std::io::Write;

use dualarm_core::model::Scenario;
use dualarm_core::run::{simulate, Trace};

fn write_csv(tr: &Trace, path: &str) -> std::io::Result<()> {
    let n = tr.n();
    let tmp = format!("{path}.tmp");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
    let mut head = vec!["t".to_string()];
    for (name, w) in [
        ("q", n),
        ("qd", n),
        ("tau", n),
        ("phi", 3),
        ("phi_dot", 3),
        ("f", tr.m2),
        ("v_i", tr.nb),
        ("v_id", tr.nb),
        ("delta", 2),
        ("e", 3),
        ("n_dot", tr.nr),
        ("n_dot_d", tr.nr),
        ("w", 2),
        ("fallback", 2),
    ] {
        head.extend((0..w).map(|k| format!("{name}{k}")));
    }
    head.push("residual".into());
    writeln!(f, "{}", head.join(","))?;
    for r in 0..tr.len {
        let mut row = vec![tr.t[r]];
        for (v, w) in [
            (&tr.q, n),
            (&tr.qd, n),
            (&tr.tau, n),
            (&tr.phi, 3),
            (&tr.phi_dot, 3),
            (&tr.f, tr.m2),
            (&tr.v_i, tr.nb),
            (&tr.v_id, tr.nb),
            (&tr.delta, 2),
            (&tr.e, 3),
            (&tr.n_dot, tr.nr),
            (&tr.n_dot_d, tr.nr),
            (&tr.w, 2),
            (&tr.fallback, 2),
        ] {
            row.extend_from_slice(&v[r * w..(r + 1) * w]);
        }
        row.push(tr.residual[r]);
        let s: Vec<String> = row.iter().map(|x| format!("{x:e}")).collect();
        writeln!(f, "{}", s.join(","))?;
    }
    f.flush()?;
    drop(f);
    std::fs::rename(tmp, path)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: paper SCENARIO.json [OUT.csv]");
        std::process::exit(2);
    };
    let s = match Scenario::load(path) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    let t0 = std::time::Instant::now();
    let tr = match simulate(&s) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    let wall = t0.elapsed().as_secs_f64();
    let last = tr.len - 1;
    let e = &tr.e[3 * last..3 * last + 3];
    let min_delta = tr.delta.iter().cloned().fold(f64::INFINITY, f64::min);
    println!(
        "{}: {} steps in {:.3} s; final |e_xy| = {:.3e} m, e_theta = {:.3e} rad, V_I = {:.6} N, \
         w1 {:.4} -> {:.4}, w2 {:.4} -> {:.4}, min delta = {:.3e} m{}",
        s.name,
        tr.len,
        wall,
        e[0].hypot(e[1]),
        e[2],
        tr.v_i[last * tr.nb],
        tr.w[0],
        tr.w[2 * last],
        tr.w[1],
        tr.w[2 * last + 1],
        min_delta,
        tr.failure
            .as_ref()
            .map(|f| format!("; FAILED: {f}"))
            .unwrap_or_default()
    );
    if let Some(out) = args.get(2) {
        if let Err(e) = write_csv(&tr, out) {
            eprintln!("error: {out}: {e}");
            std::process::exit(2);
        }
    }
    if tr.failure.is_some() {
        std::process::exit(1);
    }
}
