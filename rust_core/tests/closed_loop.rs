//! Closed-loop tests on the Rust plant: the paper's claims for both controllers, and one test
//! per docs/equations.md change showing what reverting it alone does.

use dualarm_core::model::{ControllerParams, Scenario};
use dualarm_core::run::simulate;
use dualarm_core::trace::Trace;

fn scenario(name: &str) -> Scenario {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../models")
        .join(name);
    Scenario::load(p).unwrap()
}

fn run(s: &Scenario) -> Trace {
    simulate(s).unwrap()
}

fn last3(v: &[f64]) -> [f64; 3] {
    let n = v.len();
    [v[n - 3], v[n - 2], v[n - 1]]
}

/// Max |V_I - V_Id| over t >= t0.
fn vi_err_after(tr: &Trace, t0: f64) -> f64 {
    (0..tr.len)
        .filter(|&r| tr.t[r] >= t0)
        .map(|r| (tr.v_i[r] - tr.v_id[r]).abs())
        .fold(0.0, f64::max)
}

fn min_delta(tr: &Trace) -> f64 {
    tr.delta.iter().cloned().fold(f64::INFINITY, f64::min)
}

fn peak_tau(tr: &Trace) -> f64 {
    tr.tau.iter().map(|x| x.abs()).fold(0.0, f64::max)
}

/// Max |n_dot - n_dot_d| over t >= t0, relative to max |n_dot_d| over the run.
fn null_tracking(tr: &Trace, t0: f64) -> f64 {
    let scale = tr.n_dot_d.iter().map(|x| x.abs()).fold(0.0, f64::max);
    let err = (0..tr.len)
        .filter(|&r| tr.t[r] >= t0)
        .flat_map(|r| (0..tr.shape.nr).map(move |k| (r, k)))
        .map(|(r, k)| (tr.n_dot[r * tr.shape.nr + k] - tr.n_dot_d[r * tr.shape.nr + k]).abs())
        .fold(0.0, f64::max);
    err / scale
}

fn w_end(tr: &Trace) -> [f64; 2] {
    [tr.w[2 * tr.len - 2], tr.w[2 * tr.len - 1]]
}

fn check_paper_claims(name: &str, pos_tol: f64, ang_tol: f64) -> Trace {
    let s = scenario(&format!("{name}.json"));
    let tr = run(&s);
    assert!(tr.failure().is_none(), "{name}: {:?}", tr.failure());
    assert_eq!(tr.len, 4000);
    let e = last3(&tr.e);
    let exy = e[0].hypot(e[1]);
    assert!(exy < pos_tol, "{name}: final position error {exy:e} m");
    assert!(
        e[2].abs() < ang_tol,
        "{name}: final angle error {:e} rad",
        e[2]
    );
    assert!(exy < 1e-3 && e[2].abs() < 1e-3);
    assert!(
        min_delta(&tr) > 0.0,
        "{name}: contact lost (min delta {:e})",
        min_delta(&tr)
    );
    let v_last = tr.v_i[tr.len - 1];
    assert!((v_last - 10.0).abs() < 1e-3, "{name}: final V_I = {v_last}");
    // docs/equations.md: within 1% after 0.355 s (RAC).
    assert!(
        vi_err_after(&tr, 0.36) < 0.1,
        "{name}: V_I not within 1% after 0.36 s: {}",
        vi_err_after(&tr, 0.36)
    );
    // Null motion: manipulability up ~65% (docs/equations.md: 0.096 -> 0.159), more than without.
    let no_null = run(&scenario(&format!("{name}.json")).with_kappa(0.0));
    assert!(no_null.failure().is_none());
    let (w0, w1, wn) = ([tr.w[0], tr.w[1]], w_end(&tr), w_end(&no_null));
    for i in 0..2 {
        assert!(
            w1[i] > wn[i] + 0.03,
            "{name}: arm {i}: w {} with null motion vs {} without",
            w1[i],
            wn[i]
        );
        let gain = w1[i] / w0[i] - 1.0;
        assert!(
            (0.60..0.70).contains(&gain),
            "{name}: arm {i}: manipulability gain {gain}"
        );
    }
    // n_dot tracks n_dot_d once the step transient has passed.
    let trk = null_tracking(&tr, 0.5);
    assert!(
        trk < 0.02,
        "{name}: null tracking error {trk} of max |n_dot_d|"
    );
    tr
}

#[test]
fn rac_reaches_paper_figures() {
    let tr = check_paper_claims("paper_rac", 1e-5, 1e-4);
    assert!(vi_err_after(&tr, 3.0) < 1e-3);
}

#[test]
fn impedance_reaches_paper_figures_and_eq14_steady_state() {
    let tr = check_paper_claims("paper_impedance", 5e-6, 2e-5);
    // Eq. (14) at rest: f_I - f_Id = K_I e_I with e_I = B^T (p_d - p). With p_d pushed in by
    // f_Id / K, e_I = 2 (f_Id - f_I) / K (object at rest, equal penetrations), so the
    // predicted steady state is f_I = f_Id exactly; check the trace against the relation.
    let s = scenario("paper_impedance.json");
    let ControllerParams::Impedance(g) = &s.controller else {
        panic!()
    };
    let k = s.model.contact.k_stiff;
    let r = tr.len - 1;
    let (d1, d2) = (tr.delta[2 * r], tr.delta[2 * r + 1]);
    let f_id = 10.0;
    let e_i = 2.0 * f_id / k - d1 - d2; // B^T (p_d - p) at the desired pose
    let predicted = f_id + g.k_i * e_i; // eq. 14 with e_I_dot = e_I_dd = 0
    let vi = tr.v_i[r];
    assert!(
        (vi - predicted).abs() < 2e-3,
        "V_I {vi} vs eq. 14 prediction {predicted}"
    );
    assert!((vi - f_id).abs() < 1e-3);
}

fn with_switch(name: &str, f: impl Fn(&mut ControllerParams)) -> Trace {
    let mut s = scenario(name);
    f(&mut s.controller);
    run(&s)
}

fn first_contact_loss(tr: &Trace) -> Option<f64> {
    (0..tr.len)
        .find(|&r| tr.delta[2 * r].min(tr.delta[2 * r + 1]) <= 0.0)
        .map(|r| tr.t[r])
}

#[test]
fn rac_paper_literal_diverges() {
    let tr = with_switch("paper_rac.json", |c| {
        if let ControllerParams::Rac(g) = c {
            g.tip_velocity_feedback = false;
            g.squeeze_damping = false;
        }
    });
    assert!(tr.diverged(), "paper-literal eq. 12 should diverge");
    // The oscillation grows from t = 0; contact is first lost at 0.285 s here, the run is
    // flagged diverged (pose error > 0.5) at 0.60 s; on an ideal closed chain: 0.51 s (docs/equations.md).
    let t = first_contact_loss(&tr).unwrap();
    assert!((0.2..0.7).contains(&t), "contact lost at {t} s");
    assert!(tr.t[tr.len - 1] < 1.0);
}

#[test]
fn rac_without_tip_velocity_feedback_alone_diverges() {
    let tr = with_switch("paper_rac.json", |c| {
        if let ControllerParams::Rac(g) = c {
            g.tip_velocity_feedback = false;
        }
    });
    assert!(tr.diverged());
    assert!(first_contact_loss(&tr).unwrap() < 1.0);
}

#[test]
fn rac_without_squeeze_damping_alone_diverges() {
    // K_fi = 30 exceeds the stability bound (1 + K_fp)^2 D / Lambda ~ 12 of the undamped loop.
    let tr = with_switch("paper_rac.json", |c| {
        if let ControllerParams::Rac(g) = c {
            g.squeeze_damping = false;
        }
    });
    assert!(tr.diverged());
    assert!(first_contact_loss(&tr).unwrap() < 2.0);
}

#[test]
fn impedance_printed_force_sign_diverges() {
    let tr = with_switch("paper_impedance.json", |c| {
        if let ControllerParams::Impedance(g) = c {
            g.corrected_force_sign = false;
        }
    });
    assert!(tr.diverged());
    let t = first_contact_loss(&tr).unwrap();
    assert!(
        t < 0.4,
        "contact lost at {t} s (docs/equations.md: diverges at ~0.21 s)"
    );
}

#[test]
fn impedance_printed_b_raises_peak_torque() {
    // docs/equations.md: the printed B halves M_I in effect and raises the peak torque 10.7 -> 18.5 N m.
    let good = run(&scenario("paper_impedance.json"));
    let printed = with_switch("paper_impedance.json", |c| {
        if let ControllerParams::Impedance(g) = c {
            g.b_projection = false;
        }
    });
    assert!(printed.failure().is_none());
    let (a, b) = (peak_tau(&good), peak_tau(&printed));
    assert!((a - 10.7).abs() < 1.0, "peak torque with projection {a}");
    assert!(b > 1.5 * a, "peak torque printed B {b} vs projection {a}");
}

#[test]
fn impedance_without_pushed_desired_points_settles_low() {
    // V_I settles at K / (K + 2 K_I) f_Id = 9.709 N instead of 10.
    let tr = with_switch("paper_impedance.json", |c| {
        if let ControllerParams::Impedance(g) = c {
            g.push_desired = false;
        }
    });
    let vi = tr.v_i[tr.len - 1];
    let predicted = 1e4 / (1e4 + 2.0 * 150.0) * 10.0;
    assert!((vi - predicted).abs() < 2e-3, "V_I {vi} vs {predicted}");
}

#[test]
fn rac_peak_torque_is_at_the_start() {
    let tr = run(&scenario("paper_rac.json"));
    let n = tr.n();
    let peak = peak_tau(&tr);
    let early = tr.tau[..50 * n].iter().map(|x| x.abs()).fold(0.0, f64::max);
    assert!(
        (early - peak).abs() < 1e-12,
        "peak {peak} not in the first 50 ms ({early})"
    );
}

#[test]
fn near_singular_path_engages_fallback_and_stays_bounded() {
    // Arm 1 is asked to reach 3.4 mm beyond its full length: J loses rank at the end.
    let s = scenario("near_singular_rac.json");
    let tr = run(&s);
    assert!(tr.failure().is_none(), "{:?}", tr.failure());
    let first = (0..tr.len)
        .find(|&r| tr.fallback[2 * r] > 0.5)
        .expect("fallback never engaged");
    assert!(
        tr.t[first] > 1.0,
        "fallback engaged too early: {}",
        tr.t[first]
    );
    assert!(
        tr.fallback[2 * (tr.len - 1)] > 0.5,
        "arm 1 should end in the fallback"
    );
    assert!(
        tr.fallback.iter().skip(1).step_by(2).all(|&f| f == 0.0),
        "arm 2 never singular"
    );
    assert!(peak_tau(&tr) < 100.0, "peak torque {}", peak_tau(&tr));
    assert!(tr.qd.iter().all(|x| x.abs() < 10.0));
    assert!(min_delta(&tr) > 0.0);
    let e = last3(&tr.e);
    assert!(e[0].hypot(e[1]) < 0.01, "final error {e:?}");
    // Without the fallback the same run diverges (torques beyond 1e5 N m were measured).
    let mut s0 = s.clone();
    s0.singular.cond_threshold = 0.0;
    assert!(run(&s0).diverged());
}

/// FNV-1a (64 bit) over the bit patterns of every value of every trace column, in column
/// order: a digest that changes when any value changes in its last bit.
fn digest(tr: &Trace) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for (_, v, w) in tr.columns() {
        for x in &v[..tr.len * w] {
            for b in x.to_bits().to_le_bytes() {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    h
}

/// The point-grasp traces, bit for bit, as recorded before the core's modules were rearranged
/// (a refactor must not change a single bit of them; the digests are of this machine's
/// x86_64 build: the arithmetic is IEEE without FMA contraction, so they hold on x86_64).
#[test]
fn point_grasp_traces_are_bit_identical_to_the_recorded_ones() {
    let want = [
        ("paper_rac.json", DIGESTS[0]),
        ("paper_impedance.json", DIGESTS[1]),
        ("near_singular_rac.json", DIGESTS[2]),
    ];
    let got: Vec<u64> = want
        .iter()
        .map(|(n, _)| digest(&run(&scenario(n))))
        .collect();
    for ((name, d), g) in want.iter().zip(&got) {
        assert_eq!(g, d, "{name}: digest {g:#018x} (all: {got:#018x?})");
    }
}

const DIGESTS: [u64; 3] = [
    0x48a4_c24e_1032_3cbd,
    0x5fb0_6121_1599_da88,
    0x7a37_887f_7daf_f9f7,
];
