//! What each computation costs, and the one place that refuses a request over budget
//! before anything is allocated.
//!
//! Every entry point (the CLI's verbs, `kfsc check`, the Python functions, and
//! [`crate::experiment::plan()`]) asks here first, so a request for terabytes is an input
//! error naming the argument to change, never an allocation failure, and `kfsc check`
//! refuses exactly what `kfsc run` would.
//!
//! Costs, in bytes of `f64` (8 bytes each), conservative:
//! - a trajectory of `T` samples and `w` columns: `8 T w`;
//! - identification (Algorithm 1) with `m` outputs and horizons `p, f`: the joint
//!   covariance of the stacked past and future, `s = m (p + f)` square, and the
//!   factorisations of its blocks: `8 * 8 s^2`; and `s <= MAX_STACK` (the SVD is `O(s^3)`);
//! - problem (7) over `T_h` steps for order `n` and `m` outputs (the SLS formulation linear in
//!   `T_h`, with a dense SOC): `8 * 50 T_h (n + m)^2`, and `T_h <= MAX_HORIZON`;
//! - a run: each worker holds one trial (the above at the largest `T`), and the run keeps
//!   [`ROW_BYTES`] per finished trial (its row, for the report and `trials.jsonl`).
//!
//! The budget is the memory the machine has, read once: the least of `MemAvailable` in
//! `/proc/meminfo`, the soft address-space limit (`ulimit -v`, `/proc/self/limits`) and the
//! cgroup's `memory.max`; or the environment variable `KFSC_MEMORY_LIMIT` (bytes, or with a
//! suffix `K`, `M`, `G`, `T`: `4G`), which overrides them. Where none can be read (not
//! Linux), [`FALLBACK_BYTES`].

use std::sync::OnceLock;

use crate::error::{Error, Result};

/// Largest FIR horizon `T_h` of problem (7): the design and the exact evaluation of a FIR
/// filter take time growing with `T_h` (the evaluation quadratically), so a longer horizon
/// would run for hours whatever the memory.
pub const MAX_HORIZON: usize = 100_000;

/// Largest stacked dimension `m (p + f)` of identification (and `m max(p, f)` of `C_ID`):
/// its dense SVD and eigendecompositions take `O(s^3)` time (minutes at 4096).
pub const MAX_STACK: usize = 4096;

/// Most points of a `[sweep]` (the product of its lists' lengths): each is validated and
/// planned before the run starts.
pub const MAX_SWEEP_POINTS: usize = 100_000;

/// Bytes a run keeps per finished trial (its row with the strings it carries, its key).
pub const ROW_BYTES: u64 = 1024;

/// The budget where the machine's memory cannot be read: 4 GiB.
pub const FALLBACK_BYTES: u64 = 4 << 30;

/// Most worker threads per core: more only add memory and switching, never speed.
pub const THREADS_PER_CORE: usize = 4;

/// The memory budget and where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Budget {
    /// Bytes.
    pub bytes: u64,
    /// Where the number came from (`KFSC_MEMORY_LIMIT`, `MemAvailable`, ...).
    pub source: &'static str,
}

/// The budget of this process, read once.
pub fn budget() -> Result<&'static Budget> {
    static BUDGET: OnceLock<Result<Budget>> = OnceLock::new();
    BUDGET.get_or_init(read_budget).as_ref().map_err(Clone::clone)
}

/// Parses a size: whole bytes, or a number with the suffix `K`, `M`, `G` or `T` (powers of
/// 1024; a trailing `B` or `iB` is allowed: `512MiB`).
pub fn parse_size(text: &str) -> Option<u64> {
    let t = text.trim();
    let t = t.strip_suffix("iB").or_else(|| t.strip_suffix('B')).unwrap_or(t);
    let (digits, shift) = match t.chars().last()? {
        'K' | 'k' => (&t[..t.len() - 1], 10),
        'M' | 'm' => (&t[..t.len() - 1], 20),
        'G' | 'g' => (&t[..t.len() - 1], 30),
        'T' | 't' => (&t[..t.len() - 1], 40),
        _ => (t, 0),
    };
    let x: f64 = digits.trim().parse().ok()?;
    let bytes = x * (1u64 << shift) as f64;
    (x.is_finite() && x > 0.0 && bytes < u64::MAX as f64).then_some(bytes as u64)
}

fn read_budget() -> Result<Budget> {
    if let Ok(text) = std::env::var("KFSC_MEMORY_LIMIT") {
        let bytes = parse_size(&text).ok_or_else(|| {
            Error::invalid(
                "KFSC_MEMORY_LIMIT",
                format!("{text:?}"),
                "a positive size in bytes, or with K, M, G, T (4G)",
            )
        })?;
        return Ok(Budget { bytes, source: "KFSC_MEMORY_LIMIT" });
    }
    let mut best: Option<Budget> = None;
    let mut consider = |bytes: Option<u64>, source: &'static str| {
        if let Some(b) = bytes.filter(|b| *b > 0) {
            if best.as_ref().is_none_or(|x| b < x.bytes) {
                best = Some(Budget { bytes: b, source });
            }
        }
    };
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok();
    consider(
        meminfo.as_deref().and_then(|t| {
            let line = t.lines().find(|l| l.starts_with("MemAvailable:"))?;
            let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
            kb.checked_mul(1024)
        }),
        "MemAvailable in /proc/meminfo",
    );
    let limits = std::fs::read_to_string("/proc/self/limits").ok();
    consider(
        limits.as_deref().and_then(|t| {
            let line = t.lines().find(|l| l.starts_with("Max address space"))?;
            line.split_whitespace().nth(3)?.parse().ok()
        }),
        "the address-space limit (ulimit -v)",
    );
    let cgroup = std::fs::read_to_string("/sys/fs/cgroup/memory.max").ok();
    consider(cgroup.as_deref().and_then(|t| t.trim().parse().ok()), "the cgroup's memory.max");
    Ok(best.unwrap_or(Budget { bytes: FALLBACK_BYTES, source: "the default (memory not readable)" }))
}

/// A byte count as people read it (`1.5 GiB`).
pub fn human(bytes: u64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"];
    let mut x = bytes as f64;
    let mut i = 0;
    while x >= 1024.0 && i + 1 < units.len() {
        x /= 1024.0;
        i += 1;
    }
    if i == 0 {
        format!("{bytes} B")
    } else {
        format!("{x:.1} {}", units[i])
    }
}

/// [`human`] of a byte count, or `more than 16 EiB` for `None` (an overflow).
pub fn human_needed(bytes: Option<u64>) -> String {
    bytes.map_or("more than 16 EiB".into(), human)
}

/// Refuses `what` when it needs more than the budget (`None`: more than 2^64 bytes);
/// `argument` names what to change.
pub fn check_bytes(what: &str, bytes: Option<u64>, argument: &str) -> Result<()> {
    let b = budget()?;
    match bytes {
        Some(n) if n <= b.bytes => Ok(()),
        _ => Err(Error::OverBudget {
            what: what.into(),
            needed: bytes,
            budget: b.bytes,
            origin: b.source,
            argument: argument.into(),
        }),
    }
}

fn mul(factors: &[usize]) -> Option<u64> {
    factors.iter().try_fold(1u64, |acc, &f| acc.checked_mul(f as u64))
}

/// Bytes of a `samples x width` trajectory.
pub fn trajectory_bytes(samples: usize, width: usize) -> Option<u64> {
    mul(&[samples, width.max(1), 8])
}

/// Refuses a trajectory of `samples x width` over budget.
pub fn check_trajectory(samples: usize, width: usize, argument: &str) -> Result<()> {
    check_bytes(
        &format!("a trajectory of {samples} samples x {width} columns"),
        trajectory_bytes(samples, width),
        argument,
    )
}

/// Bytes of identification with `m` outputs and horizons `past`, `future`.
pub fn identification_bytes(m: usize, past: usize, future: usize) -> Option<u64> {
    let s = past.checked_add(future)?.checked_mul(m.max(1))?;
    mul(&[s, s, 64])
}

/// Refuses identification whose stacked dimension `m (p + f)` exceeds [`MAX_STACK`] or whose
/// covariances exceed the budget.
pub fn check_identification(m: usize, past: usize, future: usize, argument: &str) -> Result<()> {
    let s = past.checked_add(future).and_then(|s| s.checked_mul(m.max(1)));
    if s.is_none_or(|s| s > MAX_STACK) {
        return Err(Error::invalid(
            argument,
            format!("past = {past}, future = {future} with m = {m} outputs"),
            format!(
                "m (past + future) <= {MAX_STACK} (the covariance of the stacked outputs is that square and its SVD \
                 takes cubic time)"
            ),
        ));
    }
    check_bytes(
        &format!("identification with m = {m}, past = {past}, future = {future}"),
        identification_bytes(m, past, future),
        argument,
    )
}

/// Refuses a horizon over [`MAX_HORIZON`] (in any model).
pub fn check_horizon(horizon: usize, argument: &str) -> Result<()> {
    if horizon > MAX_HORIZON {
        return Err(Error::invalid(
            argument,
            horizon,
            format!(
                "a FIR horizon of at most {MAX_HORIZON} (problem (7) and its evaluation take time growing with it)"
            ),
        ));
    }
    Ok(())
}

/// Bytes of problem (7) over `horizon` steps for order `n` and `m` outputs.
pub fn sls_bytes(n: usize, m: usize, horizon: usize) -> Option<u64> {
    let w = n.checked_add(m)?;
    mul(&[horizon, w, w, 8 * 50])
}

/// Refuses problem (7) with a horizon over [`MAX_HORIZON`] or over budget.
pub fn check_sls(n: usize, m: usize, horizon: usize, argument: &str) -> Result<()> {
    check_horizon(horizon, argument)?;
    check_bytes(
        &format!("the robust design (problem (7)) over horizon {horizon} for n = {n}, m = {m}"),
        sls_bytes(n, m, horizon),
        argument,
    )
}

/// Refuses `C_ID` (31) for `m` outputs and horizons `past`, `future`: its dense matrices are
/// `m max(p, f)` square.
pub fn check_c_id(m: usize, past: usize, future: usize, argument: &str) -> Result<()> {
    let s = past.max(future).checked_mul(m.max(1));
    if s.is_none_or(|s| s > MAX_STACK) {
        return Err(Error::invalid(
            argument,
            format!("past = {past}, future = {future} with m = {m} outputs"),
            format!("m max(past, future) <= {MAX_STACK} (C_ID needs dense eigendecompositions of that size)"),
        ));
    }
    let s = s.unwrap_or(usize::MAX);
    check_bytes(&format!("C_ID with m = {m}, past = {past}, future = {future}"), mul(&[s, s, 64]), argument)
}

/// The worker threads a run may use: `0` is every core; more than [`THREADS_PER_CORE`] per
/// core is refused.
pub fn check_threads(threads: usize, argument: &str) -> Result<usize> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if threads > THREADS_PER_CORE * cores {
        return Err(Error::invalid(
            argument,
            threads,
            format!(
                "at most {} worker threads ({THREADS_PER_CORE} per core on this machine's {cores}), or 0 for one per core",
                THREADS_PER_CORE * cores
            ),
        ));
    }
    Ok(if threads == 0 { cores } else { threads })
}

/// The sizes of a Monte Carlo run that set its memory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSize {
    /// Outputs `m` of the true system.
    pub outputs: usize,
    /// Largest identified order.
    pub order: usize,
    /// Largest sample length.
    pub samples: usize,
    /// Largest `past` and `future`.
    pub past: usize,
    /// Largest `future`.
    pub future: usize,
    /// Largest robust horizon.
    pub horizon: usize,
    /// Trials in the run (points x lengths x trials), `None` on overflow.
    pub trials: Option<usize>,
    /// Worker threads.
    pub threads: usize,
}

/// Refuses a run whose workers and kept rows exceed the budget (see the module docs).
pub fn check_run(size: &RunSize) -> Result<()> {
    let m = size.outputs;
    check_identification(m, size.past, size.future, "identification.past / identification.future")?;
    check_sls(size.order, m, size.horizon, "robust.horizon")?;
    check_trajectory(size.samples, m, "experiment.samples (--samples)")?;
    let per_trial = [
        trajectory_bytes(size.samples, m),
        identification_bytes(m, size.past, size.future),
        sls_bytes(size.order, m, size.horizon),
    ]
    .into_iter()
    .try_fold(0u64, |acc, b| acc.checked_add(b?));
    let trials = size.trials.and_then(|t| u64::try_from(t).ok());
    let workers = trials.map(|t| t.min(size.threads as u64));
    let kept = trials.and_then(|t| t.checked_mul(ROW_BYTES));
    let working = per_trial.zip(workers).and_then(|(p, w)| p.checked_mul(w));
    let total = kept.zip(working).and_then(|(k, w)| k.checked_add(w));
    let trials_text = size.trials.map_or("more than 2^64".into(), |t| t.to_string());
    check_bytes(
        &format!(
            "a run of {trials_text} trials (kept at {} each) on {} worker(s) of one trial each (T = {})",
            human(ROW_BYTES),
            size.threads,
            size.samples
        ),
        total,
        "experiment.trials (--trials), experiment.samples (--samples) or experiment.threads (--threads)",
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_with_suffixes() {
        assert_eq!(parse_size("4096"), Some(4096));
        assert_eq!(parse_size("4G"), Some(4 << 30));
        assert_eq!(parse_size("512MiB"), Some(512 << 20));
        assert_eq!(parse_size("1.5k"), Some(1536));
        assert_eq!(parse_size("-1"), None);
        assert_eq!(parse_size("lots"), None);
        assert_eq!(parse_size(""), None);
    }

    #[test]
    fn absurd_requests_are_refused_naming_the_argument() {
        let e = check_trajectory(100_000_000_000_000, 1, "--samples").unwrap_err();
        assert!(e.is_input_error() && e.to_string().contains("--samples"), "{e}");
        let e = check_trajectory(usize::MAX, 3, "--samples").unwrap_err();
        assert!(e.to_string().contains("more than 16 EiB"), "{e}");
        let e = check_sls(3, 1, 100_000_000, "--horizon").unwrap_err();
        assert!(e.is_input_error() && e.to_string().contains("--horizon"), "{e}");
        let e = check_identification(1, 100_000, 5, "past").unwrap_err();
        assert!(e.to_string().contains("past"), "{e}");
        check_sls(3, 1, 30, "--horizon").unwrap();
        check_identification(1, 5, 5, "past").unwrap();
        assert!(check_threads(1_000_000, "threads").is_err());
        assert!(check_threads(0, "threads").unwrap() >= 1);
    }

    #[test]
    fn a_run_counts_its_kept_rows_and_workers() {
        let size = RunSize {
            outputs: 1,
            order: 3,
            samples: 1000,
            past: 5,
            future: 5,
            horizon: 30,
            trials: Some(1000),
            threads: 2,
        };
        check_run(&size).unwrap();
        let e = check_run(&RunSize { trials: Some(1usize << 60), ..size }).unwrap_err();
        assert!(e.to_string().contains("--trials"), "{e}");
        assert!(check_run(&RunSize { trials: None, ..size }).is_err());
    }
}
