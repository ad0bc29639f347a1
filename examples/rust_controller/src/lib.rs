//! A compiled controller library in Rust: the built-in controller of a planar scenario (RAC,
//! eq. 12, or impedance, eq. 17, as the scenario says) behind the C ABI of
//! `include/dualarm_controller.h` ([`dualarm_core::abi`]).
//!
//! `create` reads the scenario the host hands over (JSON, its model inline) with the core's
//! reader and builds `dualarm_core::control::from_scenario`; `step` turns the protocol's flat
//! vectors back into the core's measurement and steps it. Run through the harness it gives the
//! built-in controller's trace bit for bit (tests/test_compiled.py):
//!
//! ```text
//! cargo build --release -p dualarm-example-controller
//! dualarm validate --scenario models/paper_rac.json \
//!     --controller target/release/libdualarm_example_controller.so
//! ```
//!
//! A 3-D scene's arms are read from MJCF or URDF by the Python side (MuJoCo's compiler), which
//! this library does not have: for a 3-D setup `create` refuses, saying so.

use std::ffi::{c_char, c_int, c_void};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use dualarm_core::abi::{self, Api, Setup};
use dualarm_core::control::{self, Controller};
use dualarm_core::model::Scenario;
use dualarm_core::signals::{Diagnostics, Measurement};

/// One controller: the core's, its measurement and diagnostics buffers.
struct Ctl {
    inner: Box<dyn Controller + Send + Sync>,
    meas: Measurement,
    diag: Diagnostics,
}

/// `f()`'s result, or its error (a panic too) written into `err`.
///
/// # Safety
/// `err` is null or `len` writable bytes.
unsafe fn guarded<T>(
    err: *mut c_char,
    len: usize,
    fail: T,
    f: impl FnOnce() -> Result<T, String>,
) -> T {
    let msg = match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => return v,
        Ok(Err(msg)) => msg,
        Err(_) => "panicked".to_string(),
    };
    // SAFETY: the caller's promise.
    unsafe { abi::write_err(err, len, &msg) };
    fail
}

fn build(s: &Setup) -> Result<Ctl, String> {
    if s.abi != abi::ABI {
        return Err(format!(
            "host speaks ABI {}, this library {}",
            s.abi,
            abi::ABI
        ));
    }
    if s.dim != 2 {
        return Err(
            "this example runs planar scenarios only (a 3-D scene's arms come from \
                    MuJoCo's compiler on the Python side)"
                .into(),
        );
    }
    // SAFETY: the host's string, valid during create.
    let text = unsafe { abi::text(s.scenario_json) }.ok_or("no scenario_json")?;
    let scen = Scenario::from_json_str(&text, "scenario_json", Path::new("."))
        .map_err(|e| e.to_string())?;
    let meas = Measurement::zeros(&scen.model);
    let n = meas.q.len();
    let sizes = [s.nx, s.nv, s.nf, s.ntau].map(|v| v as usize);
    if sizes != [n + 3, n + 3, meas.f.len(), n] {
        return Err(format!(
            "sizes x, v, F, tau = {sizes:?}; the scenario's model has {:?}",
            [n + 3, n + 3, meas.f.len(), n]
        ));
    }
    Ok(Ctl {
        inner: control::from_scenario(&scen),
        diag: Diagnostics::zeros(&scen.model),
        meas,
    })
}

unsafe extern "C" fn create(setup: *const Setup, err: *mut c_char, len: usize) -> *mut c_void {
    // SAFETY: the host's setup, valid during the call; err as promised.
    unsafe {
        guarded(err, len, std::ptr::null_mut(), || {
            let ctl = build(setup.as_ref().ok_or("setup is NULL")?)?;
            Ok(Box::into_raw(Box::new(ctl)).cast::<c_void>())
        })
    }
}

unsafe extern "C" fn reset(ctl: *mut c_void, err: *mut c_char, len: usize) -> c_int {
    // SAFETY: a handle of create; err as promised.
    unsafe {
        guarded(err, len, 1, || {
            (*ctl.cast::<Ctl>()).inner.reset();
            Ok(0)
        })
    }
}

#[allow(clippy::too_many_arguments)]
unsafe extern "C" fn step(
    ctl: *mut c_void,
    t: f64,
    x: *const f64,
    v: *const f64,
    f: *const f64,
    tau: *mut f64,
    err: *mut c_char,
    len: usize,
) -> c_int {
    // SAFETY: a handle of create; the buffers have the lengths of the setup (the contract).
    unsafe {
        guarded(err, len, 1, || {
            let c = &mut *ctl.cast::<Ctl>();
            let n = c.meas.q.len();
            let x = std::slice::from_raw_parts(x, n + 3);
            let v = std::slice::from_raw_parts(v, n + 3);
            let nf = c.meas.f.len();
            c.meas.t = t;
            c.meas.q.copy_from_slice(&x[..n]);
            c.meas.pose.copy_from_slice(&x[n..]);
            c.meas.qd.copy_from_slice(&v[..n]);
            c.meas.twist.copy_from_slice(&v[n..]);
            c.meas.f.copy_from_slice(std::slice::from_raw_parts(f, nf));
            let tau = std::slice::from_raw_parts_mut(tau, n);
            c.inner
                .step(&c.meas, tau, &mut c.diag)
                .map_err(|e| e.to_string())?;
            Ok(0)
        })
    }
}

unsafe extern "C" fn destroy(ctl: *mut c_void) {
    // SAFETY: a handle of create, destroyed once.
    drop(unsafe { Box::from_raw(ctl.cast::<Ctl>()) });
}

static API: Api = Api {
    abi: abi::ABI,
    reserved: 0,
    create: Some(create),
    reset: Some(reset),
    step: Some(step),
    destroy: Some(destroy),
    diagnostics: None,
    record: None,
};

/// The library's table (the ABI's one exported symbol).
#[no_mangle]
pub extern "C" fn dualarm_controller() -> *const Api {
    &API
}
