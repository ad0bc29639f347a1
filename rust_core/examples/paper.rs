//! Run a scenario on the Rust closed-chain plant without Python and write the trace as CSV.
//!
//! `cargo run --release -p dualarm-core --example paper -- models/paper_rac.json [out.csv]`
//!
//! Prints one summary line: final object position and angle error, final `V_I`, manipulability
//! at the start and end of each arm, and the failure if the run stopped early.

use std::io::Write;

use dualarm_core::model::Scenario;
use dualarm_core::run::simulate;
use dualarm_core::trace::Trace;

/// Write the trace as CSV through a temporary file and a rename (never half-written): the
/// columns and their names are [`Trace::write_csv`]'s, the same as the Python dict and `.npz`.
fn write_csv(tr: &Trace, path: &str) -> std::io::Result<()> {
    let tmp = format!("{path}.tmp");
    let result = (|| {
        let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        tr.write_csv(&mut f)?;
        f.flush()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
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
        tr.v_i[last * tr.width(dualarm_core::trace::Width::Internal)],
        tr.w[0],
        tr.w[2 * last],
        tr.w[1],
        tr.w[2 * last + 1],
        min_delta,
        tr.failure()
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
    if tr.failure().is_some() {
        std::process::exit(1);
    }
}
