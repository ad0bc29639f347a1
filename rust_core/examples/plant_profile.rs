//! Profiling aid: step the paper closed chain 200 000 periods under a fixed torque.
//! `cargo run --release -p dualarm-core --example plant_profile` (use with perf or callgrind).
fn main() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/paper_rac.json");
    let s = dualarm_core::model::Scenario::load(p).unwrap();
    let mut plant = dualarm_core::run::initial_plant(&s).unwrap();
    let tau = [1.1, -9.5, 0.88, -1.1, 9.5, -0.88];
    let t0 = std::time::Instant::now();
    let n = 200_000;
    for _ in 0..n {
        plant.step(&tau).unwrap();
        plant
            .reset(
                &[0.45, 1.62, -2.07, 2.69, -1.62, 2.07],
                &[0.0; 6],
                [0.0, 0.35, 0.0],
                [0.0; 3],
            )
            .ok();
    }
    eprintln!(
        "{:.3} us per step+reset",
        t0.elapsed().as_secs_f64() / n as f64 * 1e6
    );
}
