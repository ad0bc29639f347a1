//! The C ABI of compiled controllers, version [`ABI`]: the types of
//! `include/dualarm_controller.h`, field for field, for the host that loads a library (the
//! bindings) and for a controller written in Rust that exports one (`examples/rust_controller`).
//!
//! A library exports one function, [`ENTRY`] (`dualarm_controller`), returning its [`Api`]
//! table: `create` from a [`Setup`] (the sizes, the control period and the scenario as JSON
//! text), `reset`, `step` (the protocol's `x`, `v`, `f` in, `tau` out: the vectors of
//! [`crate::external::Flat`], world frame, SI units, planar and 3-D) and `destroy`. Every
//! function that can fail returns a nonzero code with a NUL-terminated message in the host's
//! buffer ([`write_err`]). The header's comment is the contract; `docs/compiled_controllers.md`
//! the manual.

use std::ffi::{c_char, c_int, c_void, CStr};

/// The ABI version of this crate and of `include/dualarm_controller.h`.
pub const ABI: u32 = 1;

/// The symbol a controller library exports: `const dualarm_controller_api
/// *dualarm_controller(void)`.
pub const ENTRY: &str = "dualarm_controller";

/// The most diagnostics a controller may ask to have recorded ([`Api::diagnostics`]).
pub const MAX_DIAGNOSTICS: u32 = 32;

/// [`Setup::grasp`] of a point grasp (a force per hand).
pub const GRASP_POINT: u32 = 0;

/// [`Setup::grasp`] of a rigid grasp (a force and a moment per hand).
pub const GRASP_RIGID: u32 = 1;

/// `dualarm_setup`: what a controller is created with. The pointers are valid during
/// `create` only.
#[repr(C)]
#[derive(Debug)]
pub struct Setup {
    /// The ABI version the host speaks ([`ABI`]).
    pub abi: u32,
    /// 2: a planar scenario; 3: a 3-D scenario on a scene.
    pub dim: u32,
    /// Arms around the object (2 in this version).
    pub arms: u32,
    /// [`GRASP_POINT`] or [`GRASP_RIGID`].
    pub grasp: u32,
    /// Joints of each arm (`arms` values).
    pub joints: *const u32,
    /// Length of `x` (the joints, then 3 planar or 7 in 3-D).
    pub nx: u32,
    /// Length of `v` (the joints, then 3 planar or 6 in 3-D).
    pub nv: u32,
    /// Length of `f` (2 or 3 per hand and point grasp, 3 or 6 per hand and rigid grasp).
    pub nf: u32,
    /// Length of `tau` (the joints).
    pub ntau: u32,
    /// Control period, s.
    pub dt: f64,
    /// The scenario as NUL-terminated JSON text: planar, the scenario with its model inline
    /// ([`crate::model::Scenario::document`]); 3-D, the scenario file.
    pub scenario_json: *const c_char,
    /// 3-D: the scene file as JSON text, each `arms[i].file` resolved to an absolute path;
    /// null for a planar scenario or a scene built in code.
    pub scene_json: *const c_char,
    /// 3-D: the scene file's absolute path, or null.
    pub scene_file: *const c_char,
}

/// `create`: a new controller for the setup, or null with the reason in `err`.
pub type CreateFn = unsafe extern "C" fn(*const Setup, *mut c_char, usize) -> *mut c_void;
/// `reset`: back to a new controller's state (before every run); 0 on success.
pub type ResetFn = unsafe extern "C" fn(*mut c_void, *mut c_char, usize) -> c_int;
/// `step(ctl, t, x, v, f, tau, err, err_len)`: the torques at `t` (s) into `tau`; 0 on
/// success.
pub type StepFn = unsafe extern "C" fn(
    *mut c_void,
    f64,
    *const f64,
    *const f64,
    *const f64,
    *mut f64,
    *mut c_char,
    usize,
) -> c_int;
/// `destroy`: free the controller.
pub type DestroyFn = unsafe extern "C" fn(*mut c_void);
/// `diagnostics(ctl, names, max, count, err, err_len)`: the names of the values the controller
/// wants recorded (at most `max`), asked once after `create`; 0 on success.
pub type DiagnosticsFn = unsafe extern "C" fn(
    *mut c_void,
    *mut *const c_char,
    u32,
    *mut u32,
    *mut c_char,
    usize,
) -> c_int;
/// `record(ctl, values, err, err_len)`: those values for the step just taken; 0 on success.
pub type RecordFn = unsafe extern "C" fn(*mut c_void, *mut f64, *mut c_char, usize) -> c_int;
/// The exported entry point: the library's table.
pub type EntryFn = unsafe extern "C" fn() -> *const Api;

/// `dualarm_controller_api`: a library's functions and the ABI version it was built for.
/// `reset` may be absent (null); `diagnostics` and `record` absent both or neither; the others
/// are required.
#[repr(C)]
pub struct Api {
    /// [`ABI`] of the header the library was built with.
    pub abi: u32,
    /// 0.
    pub reserved: u32,
    /// See [`CreateFn`].
    pub create: Option<CreateFn>,
    /// See [`ResetFn`] (optional).
    pub reset: Option<ResetFn>,
    /// See [`StepFn`].
    pub step: Option<StepFn>,
    /// See [`DestroyFn`].
    pub destroy: Option<DestroyFn>,
    /// See [`DiagnosticsFn`] (optional, with `record`).
    pub diagnostics: Option<DiagnosticsFn>,
    /// See [`RecordFn`] (optional, with `diagnostics`).
    pub record: Option<RecordFn>,
}

/// Write `msg` into the host's error buffer `err` of `len` bytes, cut at a character
/// boundary to fit, NUL-terminated (nothing for a null buffer or `len = 0`).
///
/// # Safety
/// `err` is null or points to `len` writable bytes.
pub unsafe fn write_err(err: *mut c_char, len: usize, msg: &str) {
    if err.is_null() || len == 0 {
        return;
    }
    let mut n = msg.len().min(len - 1);
    while !msg.is_char_boundary(n) {
        n -= 1;
    }
    // SAFETY: n < len bytes are written, then the NUL at index n < len (the caller's buffer).
    unsafe {
        std::ptr::copy_nonoverlapping(msg.as_ptr().cast::<c_char>(), err, n);
        *err.add(n) = 0;
    }
}

/// The text of a message a library wrote into `buf` (up to the first NUL; the whole buffer
/// when it wrote none), invalid UTF-8 replaced.
pub fn read_err(buf: &[c_char]) -> String {
    let bytes: Vec<u8> = buf
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

/// The UTF-8 text of a NUL-terminated string from the host, or None for null.
///
/// # Safety
/// `p` is null or a NUL-terminated string valid for the call.
pub unsafe fn text<'a>(p: *const c_char) -> Option<std::borrow::Cow<'a, str>> {
    if p.is_null() {
        None
    } else {
        // SAFETY: the caller's promise.
        Some(unsafe { CStr::from_ptr(p) }.to_string_lossy())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_cut_to_the_buffer_at_a_character_and_terminated() {
        let mut buf = [1 as c_char; 6];
        // SAFETY: buf has 6 writable bytes.
        unsafe { write_err(buf.as_mut_ptr(), buf.len(), "ab\u{e9}cdef") };
        assert_eq!(read_err(&buf), "ab\u{e9}c");
        assert_eq!(buf[5], 0);
        let mut one = [1 as c_char; 1];
        // SAFETY: one writable byte.
        unsafe { write_err(one.as_mut_ptr(), 1, "x") };
        assert_eq!(read_err(&one), "");
        // a library that wrote no NUL: the whole buffer, no overrun
        assert_eq!(read_err(&[b'o' as c_char, b'k' as c_char]), "ok");
        // SAFETY: null is allowed.
        unsafe { write_err(std::ptr::null_mut(), 8, "x") };
    }

    #[test]
    fn the_layout_is_the_headers() {
        // the C compiler's layout of the two structs on LP64 (tests/test_compiled.py compiles
        // the header and checks the same numbers with offsetof)
        assert_eq!(std::mem::size_of::<Setup>(), 72);
        assert_eq!(std::mem::offset_of!(Setup, joints), 16);
        assert_eq!(std::mem::offset_of!(Setup, dt), 40);
        assert_eq!(std::mem::offset_of!(Setup, scene_file), 64);
        assert_eq!(std::mem::size_of::<Api>(), 56);
        assert_eq!(std::mem::offset_of!(Api, record), 48);
        assert_eq!(std::mem::offset_of!(Api, step), 24);
    }
}
