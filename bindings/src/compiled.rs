//! Compiled controllers: a shared library speaking the C ABI of `include/dualarm_controller.h`
//! (`dualarm_core::abi`) as the [`TorqueSource`] of a core [`External`] controller, so that
//! its runs are observed, traced and gated as the built-in controllers', planar and 3-D.
//!
//! [`open`] loads a library and checks it before any run (a shared library for this machine,
//! the entry point, the ABI version, the required functions): every refusal is one line naming
//! the file and what was expected. [`CSource`] is one controller the library created. Python
//! sees `ControllerLibrary` (the loaded library: `dualarm.load_controller`) and
//! `CompiledController` (one controller stepped from Python: what the isolation host runs);
//! `Controller(..., library=...)` runs a library in this process on the core's loops (the
//! trusted, fast path: nothing protects the process from it).

use std::ffi::{c_char, c_void, CString};
use std::path::Path;
use std::sync::{Arc, Mutex};

use dualarm_core::abi::{self, Api, Setup};
use dualarm_core::control::Observer;
use dualarm_core::external::{External, TorqueSource};
use dualarm_core::geometry::{Dim, GraspType};
use dualarm_core::model::Scenario;
use dualarm_core::run::simulate_with;
use dualarm_core::spatial_control::{SpatialMeasurement, SpatialObserver, SpatialScenario};
use dualarm_core::spatial_object::Pose;
use dualarm_core::spatial_plant::SpatialScene;
use dualarm_core::Error;
use numpy::PyArray1;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::control::{trace_dict, PyScenario};
use crate::convert::{read_protocol, vec_to_py, IntoPy};
use crate::model::PyModel;

/// Bytes of the error buffer handed to the library.
const ERR_LEN: usize = 1024;

/// A loaded controller library and its checked table.
pub struct Library {
    api: *const Api,
    /// The file as given (every message names it).
    pub path: String,
    // last: the table points into the library, which must outlive every use of it
    _lib: libloading::Library,
}

// SAFETY: the table is the library's static storage, only read; the library stays loaded as
// long as this value (and every `CSource`, which holds it) lives.
unsafe impl Send for Library {}
// SAFETY: as above; no method mutates anything through a shared reference.
unsafe impl Sync for Library {}

impl Library {
    fn api(&self) -> &Api {
        // SAFETY: checked non-null in `open`; static storage of the loaded library.
        unsafe { &*self.api }
    }
}

/// The ELF machine number of this build's architecture (a library for another one is refused
/// by name before `dlopen`).
const HOST_MACHINE: (u16, &str) = if cfg!(target_arch = "x86_64") {
    (62, "x86_64")
} else if cfg!(target_arch = "aarch64") {
    (183, "aarch64")
} else {
    (0, std::env::consts::ARCH)
};

fn machine_name(m: u16) -> &'static str {
    match m {
        3 => "i386",
        8 => "MIPS",
        20 => "PowerPC",
        21 => "PowerPC 64",
        40 => "ARM (32-bit)",
        62 => "x86_64",
        183 => "aarch64",
        243 => "RISC-V",
        _ => "another architecture",
    }
}

/// The ELF header's verdict on `path` for this machine (Linux; elsewhere `dlopen` decides).
fn check_elf(path: &Path, shown: &str) -> Result<(), String> {
    if !cfg!(target_os = "linux") || HOST_MACHINE.0 == 0 {
        return Ok(());
    }
    use std::io::Read;
    let mut head = [0u8; 20];
    let n = std::fs::File::open(path)
        .and_then(|mut f| f.read(&mut head))
        .map_err(|e| format!("{shown}: cannot read: {e}"))?;
    if n < 20 || &head[..4] != b"\x7fELF" {
        return Err(format!(
            "{shown}: not a shared library (no ELF header; expected a .so built for {} Linux)",
            HOST_MACHINE.1
        ));
    }
    let machine = if head[5] == 2 {
        u16::from_be_bytes([head[18], head[19]])
    } else {
        u16::from_le_bytes([head[18], head[19]])
    };
    if head[4] != 2 || machine != HOST_MACHINE.0 {
        let bits = if head[4] == 1 { "32-bit " } else { "" };
        return Err(format!(
            "{shown}: a {bits}library for {} (ELF machine {machine}); this dualarm runs on 64-bit {}: rebuild it for this machine",
            machine_name(machine),
            HOST_MACHINE.1
        ));
    }
    Ok(())
}

/// `dlopen` with every symbol bound now (`RTLD_NOW`): a library with an unresolved symbol
/// (linked without a library it calls) is refused here, by name, not ended mid-run.
fn load(path: &Path) -> Result<libloading::Library, libloading::Error> {
    #[cfg(unix)]
    {
        use libloading::os::unix::{Library, RTLD_LOCAL, RTLD_NOW};
        // SAFETY: loading runs the library's initialisers: the user asked for this library
        // (the harness does it in the isolation host unless told the library is trusted).
        unsafe { Library::open(Some(path), RTLD_NOW | RTLD_LOCAL) }.map(Into::into)
    }
    #[cfg(not(unix))]
    {
        // SAFETY: as above.
        unsafe { libloading::Library::new(path) }
    }
}

/// Load the controller library at `path` and check its table: a shared library for this
/// machine exporting `dualarm_controller`, built for ABI [`abi::ABI`], with `create`, `step`
/// and `destroy`. The error is one line naming `path`.
pub fn open(path: &Path) -> Result<Library, String> {
    let shown = path.display().to_string();
    if !path.is_file() {
        return Err(format!("{shown}: no such file"));
    }
    check_elf(path, &shown)?;
    let lib = load(path).map_err(|e| {
        // the loader's own words (dlerror) are the error's source
        let why = std::error::Error::source(&e).map_or(e.to_string(), |s| s.to_string());
        format!("{shown}: cannot load it: {why}")
    })?;
    // SAFETY: the symbol's type is the header's; a library exporting another type under this
    // name breaks the contract it claims.
    let entry: abi::EntryFn = unsafe {
        *lib.get::<abi::EntryFn>(abi::ENTRY.as_bytes())
            .map_err(|_| {
                format!(
                    "{shown}: exports no {}() (the entry point of include/dualarm_controller.h)",
                    abi::ENTRY
                )
            })?
    };
    // SAFETY: the entry point takes nothing and returns a pointer to static storage.
    let api = unsafe { entry() };
    if api.is_null() {
        return Err(format!("{shown}: {}() returned NULL", abi::ENTRY));
    }
    let out = Library {
        api,
        path: shown.clone(),
        _lib: lib,
    };
    let t = out.api();
    if t.abi != abi::ABI {
        return Err(format!(
            "{shown}: built for controller ABI version {}; this dualarm speaks version {} (include/dualarm_controller.h)",
            t.abi,
            abi::ABI
        ));
    }
    for (name, present) in [
        ("create", t.create.is_some()),
        ("step", t.step.is_some()),
        ("destroy", t.destroy.is_some()),
    ] {
        if !present {
            return Err(format!(
                "{shown}: its table's {name} is NULL (create, step and destroy are required)"
            ));
        }
    }
    if t.diagnostics.is_some() != t.record.is_some() {
        return Err(format!(
            "{shown}: its table has one of diagnostics and record, not both"
        ));
    }
    Ok(out)
}

/// What a controller asked to have recorded: its names and every successful step's values
/// (a row per step, as many values as names), shared with the bindings that read them after
/// a run.
#[derive(Debug, Default)]
pub struct Recorded {
    /// The names the library gave.
    pub names: Vec<String>,
    /// The rows, flat (`rows x names.len()`).
    pub rows: Vec<f64>,
}

/// A shared [`Recorded`].
pub type Rows = Arc<Mutex<Recorded>>;

/// A diagnostic name as the header allows: letters, digits and '_', not empty.
fn name_ok(n: &str) -> bool {
    !n.is_empty() && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// What `create` is handed, owned (the [`Setup`] points into it).
pub struct SetupData {
    dim: Dim,
    /// Joints per arm (the `arms` of the setup: two in the plane, two or more in space).
    joints: Vec<u32>,
    grasp: GraspType,
    dt: f64,
    scenario: CString,
    scene: Option<CString>,
    scene_file: Option<CString>,
}

fn c_text(what: &str, s: &str) -> Result<CString, String> {
    CString::new(s).map_err(|_| format!("{what} holds a NUL byte"))
}

impl SetupData {
    /// A planar scenario's: its sizes and its document (model inline).
    pub fn planar(s: &Scenario) -> Result<SetupData, String> {
        Ok(SetupData {
            dim: Dim::Plane,
            joints: s.model.arms.iter().map(|a| a.n() as u32).collect(),
            grasp: s.model.object.grasp,
            dt: s.dt,
            scenario: c_text("the scenario", &s.document)?,
            scene: None,
            scene_file: None,
        })
    }

    /// A 3-D scenario's (`scenario` its JSON text) on a scene of arms with `joints` (per arm)
    /// and `grasp`; the scene file's text and path when there is one.
    pub fn spatial(
        joints: &[usize],
        grasp: GraspType,
        dt: f64,
        scenario: &str,
        scene: Option<&str>,
        scene_file: Option<&str>,
    ) -> Result<SetupData, String> {
        Ok(SetupData {
            dim: Dim::Space,
            joints: joints.iter().map(|n| *n as u32).collect(),
            grasp,
            dt,
            scenario: c_text("the scenario", scenario)?,
            scene: scene.map(|t| c_text("the scene", t)).transpose()?,
            scene_file: scene_file
                .map(|t| c_text("the scene's path", t))
                .transpose()?,
        })
    }

    /// Lengths of `x`, `v`, `f`, `tau`.
    fn sizes(&self) -> [usize; 4] {
        let n = self.joints.iter().sum::<u32>() as usize;
        let (pose, twist) = match self.dim {
            Dim::Plane => (3, 3),
            Dim::Space => (7, 6),
        };
        let hands = self.joints.len();
        [
            n + pose,
            n + twist,
            hands * self.grasp.per_hand(self.dim),
            n,
        ]
    }
}

/// One controller a library created: its torques for an [`External`] controller.
pub struct CSource {
    lib: Arc<Library>,
    ctl: *mut c_void,
    out: Vec<f64>,
    err: Vec<c_char>,
    sizes: [usize; 4],
    /// The values of the library's own diagnostics for the last step (none asked: empty).
    values: Vec<f64>,
    /// Its diagnostics' names and rows.
    pub recorded: Rows,
}

// SAFETY: the handle is used through `&mut self` only (one thread at a time, as the header
// allows); several handles of one library may live in different threads (the header's promise).
unsafe impl Send for CSource {}
// SAFETY: no method reads or writes through the handle from a shared reference.
unsafe impl Sync for CSource {}

impl CSource {
    /// `lib`'s `create` for `setup`; its message (named by the library) if it refuses.
    pub fn create(lib: Arc<Library>, setup: &SetupData) -> Result<CSource, String> {
        let sizes = setup.sizes();
        let s = Setup {
            abi: abi::ABI,
            dim: match setup.dim {
                Dim::Plane => 2,
                Dim::Space => 3,
            },
            arms: setup.joints.len() as u32,
            grasp: if setup.grasp.has_moment() {
                abi::GRASP_RIGID
            } else {
                abi::GRASP_POINT
            },
            joints: setup.joints.as_ptr(),
            nx: sizes[0] as u32,
            nv: sizes[1] as u32,
            nf: sizes[2] as u32,
            ntau: sizes[3] as u32,
            dt: setup.dt,
            scenario_json: setup.scenario.as_ptr(),
            scene_json: setup
                .scene
                .as_ref()
                .map_or(std::ptr::null(), |c| c.as_ptr()),
            scene_file: setup
                .scene_file
                .as_ref()
                .map_or(std::ptr::null(), |c| c.as_ptr()),
        };
        let mut err = vec![0 as c_char; ERR_LEN];
        let create = lib.api().create.expect("checked in open");
        // SAFETY: `s` and everything it points to live through the call; err is ERR_LEN bytes.
        let ctl = unsafe { create(&s, err.as_mut_ptr(), ERR_LEN) };
        if ctl.is_null() {
            return Err(format!(
                "{}: create refused: {}",
                lib.path,
                said(&abi::read_err(&err))
            ));
        }
        let mut src = CSource {
            lib,
            ctl,
            out: vec![0.0; sizes[3]],
            err,
            sizes,
            values: Vec::new(),
            recorded: Rows::default(),
        };
        let names = src.diagnostic_names()?;
        src.values = vec![0.0; names.len()];
        src.recorded.lock().unwrap().names = names;
        Ok(src)
    }

    /// The names of the diagnostics the library wants recorded (none when it has no
    /// `diagnostics`), checked as the header says; the refusal names the library.
    fn diagnostic_names(&mut self) -> Result<Vec<String>, String> {
        let Some(diagnostics) = self.lib.api().diagnostics else {
            return Ok(Vec::new());
        };
        let max = abi::MAX_DIAGNOSTICS;
        let mut ptrs = vec![std::ptr::null::<c_char>(); max as usize];
        let mut count = 0u32;
        self.err[0] = 0;
        // SAFETY: the handle is live; ptrs holds `max` entries; err is ERR_LEN bytes.
        let rc = unsafe {
            diagnostics(
                self.ctl,
                ptrs.as_mut_ptr(),
                max,
                &mut count,
                self.err.as_mut_ptr(),
                ERR_LEN,
            )
        };
        if rc != 0 {
            return Err(self.failed("diagnostics", rc));
        }
        let path = &self.lib.path;
        if count > max {
            return Err(format!("{path}: diagnostics: {count} names, at most {max}"));
        }
        let mut names: Vec<String> = Vec::new();
        for (i, p) in ptrs[..count as usize].iter().enumerate() {
            // SAFETY: the library's names are NUL-terminated and live until destroy (the
            // header); a null one is refused.
            let name = unsafe { abi::text(*p) }.map(|c| c.into_owned());
            match name {
                Some(n) if name_ok(&n) && !names.contains(&n) => names.push(n),
                Some(n) => {
                    return Err(format!(
                        "{path}: diagnostics: name {i} = {n:?}: letters, digits and '_', each once"
                    ))
                }
                None => return Err(format!("{path}: diagnostics: name {i} is NULL")),
            }
        }
        Ok(names)
    }

    /// The library's file.
    pub fn path(&self) -> &str {
        &self.lib.path
    }

    fn failed(&self, what: &str, rc: i32) -> String {
        format!(
            "{}: {what} returned {rc}: {}",
            self.lib.path,
            said(&abi::read_err(&self.err))
        )
    }
}

fn said(msg: &str) -> &str {
    if msg.is_empty() {
        "(no message)"
    } else {
        msg
    }
}

impl TorqueSource for CSource {
    fn reset(&mut self) -> Option<String> {
        self.recorded.lock().unwrap().rows.clear(); // a run's rows are the run's
        let reset = self.lib.api().reset?;
        self.err[0] = 0;
        // SAFETY: the handle is live (destroyed in Drop only); err is ERR_LEN bytes.
        let rc = unsafe { reset(self.ctl, self.err.as_mut_ptr(), ERR_LEN) };
        (rc != 0).then(|| self.failed("reset", rc))
    }

    fn step(
        &mut self,
        t: f64,
        x: &[f64],
        v: &[f64],
        f: &[f64],
        tau: &mut [f64],
    ) -> dualarm_core::Result<()> {
        let [nx, nv, nf, nt] = self.sizes;
        for (what, got, expected) in [
            ("x", x.len(), nx),
            ("v", v.len(), nv),
            ("F", f.len(), nf),
            ("tau", tau.len(), nt),
        ] {
            if got != expected {
                return Err(Error::Dimension {
                    what: what.into(),
                    expected,
                    got,
                });
            }
        }
        self.err[0] = 0;
        let step = self.lib.api().step.expect("checked in open");
        // SAFETY: every buffer has the length the setup told the library; the handle is live.
        let rc = unsafe {
            step(
                self.ctl,
                t,
                x.as_ptr(),
                v.as_ptr(),
                f.as_ptr(),
                self.out.as_mut_ptr(),
                self.err.as_mut_ptr(),
                ERR_LEN,
            )
        };
        if rc != 0 {
            return Err(Error::External {
                reason: self.failed("step", rc),
            });
        }
        if let Some(i) = self.out.iter().position(|x| !x.is_finite()) {
            return Err(Error::External {
                reason: format!(
                    "{}: step returned tau[{i}] = {} (torques must be finite)",
                    self.lib.path, self.out[i]
                ),
            });
        }
        if let Some(record) = self.lib.api().record {
            // SAFETY: values holds as many entries as the library named; the handle is live.
            let rc = unsafe {
                record(
                    self.ctl,
                    self.values.as_mut_ptr(),
                    self.err.as_mut_ptr(),
                    ERR_LEN,
                )
            };
            if rc != 0 {
                return Err(Error::External {
                    reason: self.failed("record", rc),
                });
            }
            self.recorded
                .lock()
                .unwrap()
                .rows
                .extend_from_slice(&self.values);
        }
        tau.copy_from_slice(&self.out);
        Ok(())
    }
}

impl Drop for CSource {
    fn drop(&mut self) {
        let destroy = self.lib.api().destroy.expect("checked in open");
        // SAFETY: created by this library's create, destroyed once.
        unsafe { destroy(self.ctl) };
    }
}

/// A planar scenario's controller from `lib` (in this process).
pub fn planar(lib: Arc<Library>, s: &Scenario) -> Result<External<Observer, CSource>, String> {
    let src = CSource::create(lib, &SetupData::planar(s)?)?;
    let n = s.model.arms.iter().map(|a| a.n()).sum();
    Ok(External::new::<dualarm_core::signals::Measurement>(
        Observer::new(s),
        src,
        n,
        s.dt,
    ))
}

/// A 3-D scenario's controller from `lib` on `scene` (the trajectory from `pose0`).
pub fn spatial(
    lib: Arc<Library>,
    scene: &SpatialScene,
    s: &SpatialScenario,
    text: &str,
    pose0: Pose,
    scene_doc: (Option<&str>, Option<&str>),
) -> Result<External<SpatialObserver, CSource>, String> {
    let obs = SpatialObserver::new(scene, s, pose0).map_err(|e| e.to_string())?;
    let joints: Vec<usize> = scene.arms.iter().map(|a| a.n()).collect();
    let setup = SetupData::spatial(
        &joints,
        scene.body.grasp,
        s.dt,
        text,
        scene_doc.0,
        scene_doc.1,
    )?;
    let src = CSource::create(lib, &setup)?;
    let n = obs.kin.n_total();
    Ok(External::new::<SpatialMeasurement>(obs, src, n, s.dt))
}

/// The planar `scenario` on the Rust plant (of `plant_model` when given) with a controller
/// `library` creates, in this process, no Python per period: `simulate_trace`'s dict.
#[pyfunction]
#[pyo3(signature = (scenario, library, plant_model = None))]
pub fn simulate_compiled<'py>(
    py: Python<'py>,
    scenario: &PyScenario,
    library: &PyControllerLibrary,
    plant_model: Option<&PyModel>,
) -> PyResult<Bound<'py, PyDict>> {
    let s = scenario.inner.clone();
    let pm = plant_model.map(|m| m.inner.clone());
    let mut c = planar(library.lib.clone(), &s).map_err(refused)?;
    let tr = py
        .detach(|| simulate_with(&s, pm.as_deref().unwrap_or(&s.model), &mut c))
        .py_err(py)?;
    let d = trace_dict(py, &tr)?;
    let rows = d.get_item("t")?.map_or(Ok(0), |t| t.len())?;
    add_recorded(py, &d, &c.source.recorded, rows)?;
    Ok(d)
}

/// A library's own diagnostics into a trace dict of `rows` rows: `user` (`rows x names`, the
/// first `rows` recorded) and `user_names`; nothing when it asked for none.
pub(crate) fn add_recorded(
    py: Python<'_>,
    d: &Bound<'_, PyDict>,
    recorded: &Rows,
    rows: usize,
) -> PyResult<()> {
    if let Some((names, m)) = recorded_table(recorded, rows) {
        d.set_item("user", crate::convert::mat_to_py(py, &m))?;
        d.set_item("user_names", names)?;
    }
    Ok(())
}

/// The names and the first `rows` rows (at most what was recorded) of a library's own
/// diagnostics, or None when it asked for none.
pub(crate) fn recorded_table(
    recorded: &Rows,
    rows: usize,
) -> Option<(Vec<String>, nalgebra::DMatrix<f64>)> {
    let r = recorded.lock().unwrap();
    let k = r.names.len();
    if k == 0 {
        return None;
    }
    let n = rows.min(r.rows.len() / k);
    Some((
        r.names.clone(),
        nalgebra::DMatrix::from_fn(n, k, |i, j| r.rows[i * k + j]),
    ))
}

/// A loaded controller library (module doc): `ControllerLibrary(path)`, checked at once.
#[pyclass(name = "ControllerLibrary", module = "dualarm._core", frozen)]
pub struct PyControllerLibrary {
    pub(crate) lib: Arc<Library>,
}

/// One controller a library created, stepped from Python with the protocol of user
/// controllers (`step(t, x, v, F) -> tau`, `reset()`): what the isolation host runs.
#[pyclass(name = "CompiledController", module = "dualarm._core")]
pub struct PyCompiled {
    src: Mutex<CSource>,
    buf: (Vec<f64>, Vec<f64>, Vec<f64>),
}

/// A refusal (a library that cannot be used, a `create` that failed) as the ValueError the
/// harness turns into exit 2.
pub(crate) fn refused(msg: String) -> PyErr {
    PyValueError::new_err(msg)
}

fn compiled(src: CSource) -> PyCompiled {
    let [nx, nv, nf, _] = src.sizes;
    PyCompiled {
        src: Mutex::new(src),
        buf: (vec![0.0; nx], vec![0.0; nv], vec![0.0; nf]),
    }
}

#[pymethods]
impl PyControllerLibrary {
    /// Load and check the library at `path` (ValueError naming it and what was expected).
    #[new]
    fn new(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(PyControllerLibrary {
            lib: Arc::new(open(&path).map_err(refused)?),
        })
    }

    /// The library's file, as given.
    #[getter]
    fn path(&self) -> String {
        self.lib.path.clone()
    }

    /// The ABI version it was built for (the one this module speaks).
    #[getter]
    fn abi(&self) -> u32 {
        self.lib.api().abi
    }

    /// A controller of the planar `scenario` (its `create` refusing: ValueError).
    fn planar(&self, scenario: &PyScenario) -> PyResult<PyCompiled> {
        let setup = SetupData::planar(&scenario.inner).map_err(refused)?;
        Ok(compiled(
            CSource::create(self.lib.clone(), &setup).map_err(refused)?,
        ))
    }

    /// A controller of the 3-D `scenario` (JSON text) on arms of `joints` with a rigid or a
    /// point grasp, period `dt` (s); `scene`, `scene_file`: the scene file's text and path.
    #[pyo3(signature = (joints, rigid, dt, scenario, scene = None, scene_file = None))]
    fn spatial(
        &self,
        joints: Vec<usize>,
        rigid: bool,
        dt: f64,
        scenario: &str,
        scene: Option<&str>,
        scene_file: Option<&str>,
    ) -> PyResult<PyCompiled> {
        let grasp = if rigid {
            GraspType::Rigid
        } else {
            GraspType::Point
        };
        let setup =
            SetupData::spatial(&joints, grasp, dt, scenario, scene, scene_file).map_err(refused)?;
        Ok(compiled(
            CSource::create(self.lib.clone(), &setup).map_err(refused)?,
        ))
    }

    fn __repr__(&self) -> String {
        format!("ControllerLibrary({:?})", self.lib.path)
    }
}

#[pymethods]
impl PyCompiled {
    /// The stacked joint torques (N m) for `(t, x, v, F)` (the protocol's vectors); the
    /// library's failure or non-finite torques raise RuntimeError naming it.
    #[allow(non_snake_case)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        x: &Bound<'py, PyAny>,
        v: &Bound<'py, PyAny>,
        F: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        read_protocol(py, x, v, F, &mut self.buf)?;
        let (xs, vs, fs) = &self.buf;
        let mut src = self.src.lock().unwrap();
        let mut tau = vec![0.0; src.sizes[3]];
        src.step(t, xs, vs, fs, &mut tau)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(vec_to_py(py, &tau))
    }

    /// The library's `reset` (RuntimeError naming it if it fails).
    fn reset(&mut self) -> PyResult<()> {
        match self.src.lock().unwrap().reset() {
            Some(msg) => Err(PyRuntimeError::new_err(msg)),
            None => Ok(()),
        }
    }

    /// The library's file.
    #[getter]
    fn path(&self) -> String {
        self.src.lock().unwrap().path().to_string()
    }

    /// The names of the diagnostics the library records (empty when none).
    #[getter]
    fn diagnostic_names(&self) -> Vec<String> {
        let src = self.src.lock().unwrap();
        let names = src.recorded.lock().unwrap().names.clone();
        names
    }

    /// The values of those diagnostics for the last step (as many as names).
    fn last_diagnostics<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec_to_py(py, &self.src.lock().unwrap().values)
    }
}
