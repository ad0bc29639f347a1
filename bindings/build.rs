//! Compiles `csrc/mjloop.c` (the MuJoCo side of the native coupled loop) against the C headers
//! of the installed `mujoco` Python package: the one library the loop will call at run time.
//!
//! The headers are found in `$DUALARM_MUJOCO_INCLUDE` if set, else in the package directory of
//! the first Python that can `import mujoco`: `$PYO3_PYTHON`, the active virtual environment,
//! the workspace's `.venv`, then `python3` on the `PATH` (a pip build environment has mujoco
//! from `build-system.requires`), each first as called, then without `PYTHONPATH`. Nothing of libmujoco is linked here: the loop resolves the
//! already-loaded library at run time and checks its version against these headers.

use std::path::{Path, PathBuf};
use std::process::Command;

fn mujoco_include() -> Result<PathBuf, String> {
    if let Ok(dir) = std::env::var("DUALARM_MUJOCO_INCLUDE") {
        return Ok(PathBuf::from(dir));
    }
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let mut candidates: Vec<PathBuf> = Vec::new();
    if let Ok(p) = std::env::var("PYO3_PYTHON") {
        candidates.push(p.into());
    }
    if let Ok(v) = std::env::var("VIRTUAL_ENV") {
        candidates.push(Path::new(&v).join("bin/python"));
    }
    candidates.push(manifest.join("../.venv/bin/python"));
    candidates.push("python3".into());
    let probe =
        "import mujoco, os; print(os.path.join(os.path.dirname(mujoco.__file__), 'include'))";
    let mut tried = Vec::new();
    // First as called (in pip's isolated build environment that sees its own packages,
    // mujoco from `build-system.requires`), then with that environment's path overrides
    // removed (the interpreter's own packages).
    for clean in [false, true] {
        for py in &candidates {
            let mut cmd = Command::new(py);
            cmd.args(["-c", probe]);
            if clean {
                cmd.env_remove("PYTHONPATH").env_remove("PYTHONNOUSERSITE");
            }
            if let Ok(out) = cmd.output() {
                if out.status.success() {
                    let dir = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
                    if dir.join("mujoco/mujoco.h").is_file() {
                        return Ok(dir);
                    }
                }
            }
            if !clean {
                tried.push(py.display().to_string());
            }
        }
    }
    Err(format!(
        "no Python among [{}] can import mujoco (with its C headers): install mujoco==4.0.1 \
         there or set DUALARM_MUJOCO_INCLUDE to the package's include folder",
        tried.join(", ")
    ))
}

fn main() {
    println!("cargo:rerun-if-changed=csrc/mjloop.c");
    println!("cargo:rerun-if-env-changed=DUALARM_MUJOCO_INCLUDE");
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
    println!("cargo:rerun-if-env-changed=VIRTUAL_ENV");
    let include = match mujoco_include() {
        Ok(dir) => dir,
        Err(why) => panic!("dualarm-py build: {why}"),
    };
    println!(
        "cargo:rerun-if-changed={}",
        include.join("mujoco/mujoco.h").display()
    );
    cc::Build::new()
        .file("csrc/mjloop.c")
        .include(&include)
        .flag_if_supported("-std=c11")
        .warnings(true)
        .extra_warnings(true)
        .warnings_into_errors(true)
        .opt_level(2)
        .compile("dualarm_mjloop");
}
