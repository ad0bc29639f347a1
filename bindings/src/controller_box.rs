//! The box around a user's controller: the kernel's own limits on the host process that runs
//! `--controller SPEC` (`dualarm.isolation`), so that no controller can reach the process that
//! owns the verdict.
//!
//! Entered once, in the host, after the fork and before the user's module is imported:
//! - **seccomp** (filters built by `seccompiler`): no `execve`/`execveat`, no new process
//!   (`fork`, `vfork`, a `clone` without `CLONE_THREAD`; `clone3` answers `ENOSYS`, so the C
//!   library falls back to `clone` for threads, which stay allowed), no `ptrace`,
//!   `process_vm_readv`/`writev`, `pidfd_*`, `io_uring_*`, `bpf`, `perf_event_open`,
//!   `userfaultfd`, namespaces, mounts or keys; a signal (`kill`, `tgkill`, `tkill`,
//!   `rt_(tg)sigqueueinfo`) only to the host itself. A refused call fails with `EPERM`.
//!   32-bit (`int 0x80`) system calls end the process (the filter's architecture check).
//! - **Landlock** (the `landlock` crate, ABI 6 best effort): writes of any kind (write, create,
//!   remove, rename, truncate, device ioctl) only beneath the host's own scratch folder and to
//!   `/dev/null`; no signal to, and no abstract socket of, a process outside the box.
//!
//! What the kernel lacks is reported, never silently skipped: each protection's status is
//! returned and said by the command.

use pyo3::prelude::*;

/// Enter the box (module doc) in the calling process, for good: `scratch` is the one folder
/// the process may write beneath. Returns `(protection, status)` pairs: `"seccomp"` and
/// `"landlock"`, each `"enforced"`, `"partial: ..."` or `"missing: <why>"`.
#[pyfunction]
pub fn enter_controller_box(scratch: &str) -> Vec<(String, String)> {
    imp::enter(scratch)
}

/// Make the calling process non-dumpable (`prctl(PR_SET_DUMPABLE, 0)`): no debugger attach or
/// `/proc/PID/mem` access from an unprivileged process of the same user. Returns whether it
/// took effect.
#[pyfunction]
pub fn set_undumpable() -> bool {
    imp::undumpable()
}

/// Ask the kernel to send the calling process `signal` when its parent ends
/// (`prctl(PR_SET_PDEATHSIG, signal)`): no orphan controller host or pool worker. Returns
/// whether it took effect (false off Linux).
#[pyfunction]
pub fn die_with_parent(signal: i32) -> bool {
    imp::die_with_parent(signal)
}

#[cfg(target_os = "linux")]
mod imp {
    use landlock::{
        Access, AccessFs, RestrictionStatus, Ruleset, RulesetAttr, RulesetCreatedAttr,
        RulesetStatus, Scope, ABI,
    };
    use seccompiler::{
        apply_filter_all_threads, BpfProgram, SeccompAction, SeccompCmpArgLen, SeccompCmpOp,
        SeccompCondition, SeccompFilter, SeccompRule, TargetArch,
    };
    use std::collections::BTreeMap;

    /// System calls refused whatever their arguments.
    const REFUSED: &[libc::c_long] = &[
        libc::SYS_execve,
        libc::SYS_execveat,
        libc::SYS_fork,
        libc::SYS_vfork,
        libc::SYS_ptrace,
        libc::SYS_process_vm_readv,
        libc::SYS_process_vm_writev,
        libc::SYS_pidfd_open,
        libc::SYS_pidfd_getfd,
        libc::SYS_pidfd_send_signal,
        libc::SYS_io_uring_setup,
        libc::SYS_io_uring_enter,
        libc::SYS_io_uring_register,
        libc::SYS_bpf,
        libc::SYS_perf_event_open,
        libc::SYS_userfaultfd,
        libc::SYS_unshare,
        libc::SYS_setns,
        libc::SYS_mount,
        libc::SYS_umount2,
        libc::SYS_pivot_root,
        libc::SYS_chroot,
        libc::SYS_open_by_handle_at,
        libc::SYS_kcmp,
        libc::SYS_add_key,
        libc::SYS_request_key,
        libc::SYS_keyctl,
    ];

    /// System calls whose first argument names a process: refused unless it is this one.
    const SIGNALS: &[libc::c_long] = &[
        libc::SYS_kill,
        libc::SYS_tgkill,
        libc::SYS_tkill,
        libc::SYS_rt_sigqueueinfo,
        libc::SYS_rt_tgsigqueueinfo,
    ];

    fn arch() -> Result<TargetArch, String> {
        TargetArch::try_from(std::env::consts::ARCH).map_err(|e| e.to_string())
    }

    fn refusals(pid: u32) -> Result<BpfProgram, String> {
        let err = |e: seccompiler::BackendError| e.to_string();
        let mut rules: BTreeMap<i64, Vec<SeccompRule>> = BTreeMap::new();
        for &nr in REFUSED {
            rules.insert(nr, vec![]);
        }
        for &nr in SIGNALS {
            let other =
                SeccompCondition::new(0, SeccompCmpArgLen::Dword, SeccompCmpOp::Ne, u64::from(pid))
                    .map_err(err)?;
            rules.insert(nr, vec![SeccompRule::new(vec![other]).map_err(err)?]);
        }
        let thread = libc::CLONE_THREAD as u64;
        let no_thread = SeccompCondition::new(
            0,
            SeccompCmpArgLen::Qword,
            SeccompCmpOp::MaskedEq(thread),
            0,
        )
        .map_err(err)?;
        rules.insert(
            libc::SYS_clone,
            vec![SeccompRule::new(vec![no_thread]).map_err(err)?],
        );
        program(rules, libc::EPERM)
    }

    fn clone3_unsupported() -> Result<BpfProgram, String> {
        program(BTreeMap::from([(libc::SYS_clone3, vec![])]), libc::ENOSYS)
    }

    /// The filter that fails the calls `rules` match with `errno` and allows every other.
    fn program(rules: BTreeMap<i64, Vec<SeccompRule>>, errno: i32) -> Result<BpfProgram, String> {
        let err = |e: seccompiler::BackendError| e.to_string();
        let filter = SeccompFilter::new(
            rules,
            SeccompAction::Allow,
            SeccompAction::Errno(errno as u32),
            arch()?,
        )
        .map_err(err)?;
        filter.try_into().map_err(err)
    }

    fn seccomp() -> String {
        let pid = std::process::id();
        let applied = refusals(pid)
            .and_then(|p| apply_filter_all_threads(&p).map_err(|e| e.to_string()))
            .and_then(|()| clone3_unsupported())
            .and_then(|p| apply_filter_all_threads(&p).map_err(|e| e.to_string()));
        match applied {
            Ok(()) => "enforced".into(),
            Err(e) => format!("missing: {e}"),
        }
    }

    fn landlock(scratch: &str) -> String {
        let abi = ABI::V6;
        let writes = AccessFs::from_write(abi);
        let result = Ruleset::default()
            .handle_access(writes)
            .and_then(|r| r.scope(Scope::from_all(abi)))
            .and_then(|r| r.create())
            .and_then(|r| r.add_rules(landlock::path_beneath_rules([scratch, "/dev/null"], writes)))
            .and_then(|r| r.restrict_self());
        match result {
            Ok(RestrictionStatus {
                ruleset: RulesetStatus::FullyEnforced,
                ..
            }) => "enforced".into(),
            Ok(RestrictionStatus {
                ruleset: RulesetStatus::PartiallyEnforced,
                landlock,
                ..
            }) => format!("partial: the kernel's Landlock is {landlock:?}, older than ABI 6"),
            Ok(RestrictionStatus { landlock, .. }) => {
                format!("missing: the kernel's Landlock is {landlock:?}")
            }
            Err(e) => format!("missing: {e}"),
        }
    }

    pub fn enter(scratch: &str) -> Vec<(String, String)> {
        // Landlock first: its own set-up needs no call the seccomp filter refuses, and the
        // order keeps a failure of one from hiding the other
        let landlock = landlock(scratch);
        vec![("seccomp".into(), seccomp()), ("landlock".into(), landlock)]
    }

    pub fn undumpable() -> bool {
        // SAFETY: prctl with integer arguments only
        unsafe { libc::prctl(libc::PR_SET_DUMPABLE, 0, 0, 0, 0) == 0 }
    }

    pub fn die_with_parent(signal: i32) -> bool {
        // SAFETY: prctl with integer arguments only
        unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, signal as libc::c_ulong, 0, 0, 0) == 0 }
    }
}

#[cfg(not(target_os = "linux"))]
mod imp {
    pub fn enter(_scratch: &str) -> Vec<(String, String)> {
        let why = "missing: not Linux".to_string();
        vec![("seccomp".into(), why.clone()), ("landlock".into(), why)]
    }

    pub fn undumpable() -> bool {
        false
    }

    pub fn die_with_parent(_signal: i32) -> bool {
        false
    }
}
