//! The run specification: serde types of the TOML spec file (and of the dict the Python
//! API takes), with unknown keys rejected and every default written beside its field.
//!
//! ```toml
//! [system]                 # innovations form: A, C, K, R; or noise form: A, C, Q, R, S?
//! A = [[0.8, 1.0, 0.0], [0.0, 0.9, 1.0], [0.0, 0.0, 0.9]]
//! C = [[1.0, 0.0, 0.0]]
//! K = [[1.5320], [0.9401], [0.1923]]
//! R = [[10.6414]]
//!
//! allow_unstable = false   # true: simulate and run a system with rho(A) >= 1
//! # B = [[1.0], [0.5], [0.0]]   # optional: a measured input u (n x m_u) and feedthrough
//! # D = [[0.0]]                 # D (m x m_u, default 0); then [input] says what drives u
//!
//! [input]                  # with B: "white" (covariance), "prbs" (amplitude, period) or "file" (path)
//! kind = "white"
//! covariance = [[1.0]]
//!
//! [identification]         # all optional
//! order = 3                # or "auto"; default: the true order when [system] is given
//! past = 5
//! future = 5
//! weighting = "moesp"      # or "identity"
//! noise = "covariance"     # or "algorithm1" (the paper's K^, R^)
//! refine = "auto"          # PEM from 100 output values per parameter (order <= a + 1); or "pem", "none"
//! # feedthrough = false     # with a measured input: fix D = 0 (default true: D estimated)
//! # detrend = "none"        # [data] with inputs: keep the means (default "mean": removed)
//! # balance_outputs = false # identify on y as given (default true: the outputs balanced
//! #                         # per channel by powers of two, the model mapped back)
//!
//! [robust]
//! regularization = 10.0    # or "auto": Theorem 3's admissible C on each identified model
//! horizon = 30
//! on_infeasible = "relax"  # "error" | "relax" | "ce"
//! relax_factor = 2.0
//! solver = "structured"    # or "clarabel": the explicit SOCP (small models only)
//!
//! # [data]                 # instead of [system] and [input]: a recording
//! # path = "y.csv"         # relative to the spec's folder; train_fraction = 0.7
//! # inputs = "u.csv"       # its measured inputs, or input_columns = [1] / ["u"] (0-based or header names)
//!
//! [sweep]                  # optional: dotted keys to value lists, run as their Cartesian product
//! "robust.regularization" = [2, 5, 10, 20, 50]
//! "identification.past" = [5, 10]
//! ```
//!
//! Parsing (TOML or JSON) happens in the front ends; this module only defines the types
//! and turns them into validated core objects, naming the key of any problem.

use std::collections::BTreeMap;
use std::fmt;

use faer::Mat;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::identify::{Detrend, IdentifyOptions, InputOptions, NoiseRoute, Order, Refine, Weighting};
use crate::linalg::mat_from_rows;
use crate::model::{InnovationsModel, NoiseModel, SystemModel};
use crate::sls::{InfeasiblePolicy, RobustOptions, SlsSolver};

/// Row-major nested rows, as matrices appear in spec and JSON files.
pub type Rows = Vec<Vec<f64>>;

/// A whole spec file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    /// The true system (needed for simulation and exact evaluation).
    pub system: Option<SystemSpec>,
    /// Identification settings.
    #[serde(default)]
    pub identification: IdentificationSpec,
    /// Robust filter settings.
    #[serde(default)]
    pub robust: RobustSpec,
    /// Monte Carlo settings.
    #[serde(default)]
    pub experiment: ExperimentSpec,
    /// A recorded trajectory, in place of `[system]`.
    pub data: Option<DataSpec>,
    /// `[input]`: the measured input that drives a `[system]` with `B` (absent: no input).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<InputSpec>,
    /// `[sweep]`: dotted keys (see [`SWEEP_KEYS`]) to the values they take; the run covers
    /// their Cartesian product (empty: one point, the spec as written).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub sweep: BTreeMap<String, Vec<SweepValue>>,
}

/// The keys a `[sweep]` may vary: the settings of a trial, never the system or the seeds.
pub const SWEEP_KEYS: [&str; 11] = [
    "identification.order",
    "identification.past",
    "identification.future",
    "identification.weighting",
    "identification.noise",
    "identification.refine",
    "robust.regularization",
    "robust.horizon",
    "robust.on_infeasible",
    "robust.relax_factor",
    "robust.solver",
];

/// One value of a swept key: a number or a name (`"auto"`, `"identity"`, ...).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "a number or a name (a string)")]
pub enum SweepValue {
    /// A number (whole numbers where the key needs one).
    Number(f64),
    /// A name.
    Text(String),
}

impl fmt::Display for SweepValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SweepValue::Number(x) => write!(f, "{x}"),
            SweepValue::Text(s) => write!(f, "{s:?}"),
        }
    }
}

impl SweepValue {
    /// The number, if it is one.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            SweepValue::Number(x) => Some(*x),
            SweepValue::Text(_) => None,
        }
    }
}

/// A point of a sweep: each swept key with its value there.
pub type SweepPoint = BTreeMap<String, SweepValue>;

/// `samples`: one sample length or a list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "a sample length (a whole number >= 1) or a list of them")]
pub enum SamplesSpec {
    /// One length.
    One(usize),
    /// Several.
    Many(Vec<usize>),
}

impl SamplesSpec {
    /// The lengths, as given.
    pub fn lengths(&self) -> Vec<usize> {
        match self {
            SamplesSpec::One(t) => vec![*t],
            SamplesSpec::Many(v) => v.clone(),
        }
    }
}

/// `[experiment]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExperimentSpec {
    /// Sample length(s) T (default 5000).
    pub samples: SamplesSpec,
    /// Monte Carlo trials per sample length (default 1).
    pub trials: usize,
    /// Base seed (default 0); trial seeds derive from it, T and the trial index.
    pub seed: u64,
    /// Threshold of the conditioning event `rho(A^ - L_CE C^) > condition_rho` (default 0.97).
    pub condition_rho: f64,
    /// Worker threads; 0 (default) uses every core. Results do not depend on it.
    pub threads: usize,
    /// Trials per work unit (default 25): a unit is (sweep point, sample length, block of
    /// `block` trials), so unit indices depend on the spec only, never on threads or machines.
    pub block: usize,
    /// Evaluate Theorems 1 and 3 at every trial's parameter errors (default true); their
    /// constants (`tau`, the system norms) are computed once per run, when first needed.
    #[serde(skip_serializing_if = "is_true")]
    pub guarantees: bool,
}

fn is_true(b: &bool) -> bool {
    *b
}

impl Default for ExperimentSpec {
    fn default() -> Self {
        Self {
            samples: SamplesSpec::One(5000),
            trials: 1,
            seed: 0,
            condition_rho: 0.97,
            threads: 0,
            block: 25,
            guarantees: true,
        }
    }
}

impl ExperimentSpec {
    /// Checks the values, naming the key.
    pub fn validate(&self) -> Result<()> {
        let lengths = self.samples.lengths();
        if lengths.is_empty() {
            return Err(Error::invalid("experiment.samples", "[]", "a sample length or a non-empty list of them"));
        }
        if let Some(t) = lengths.iter().find(|&&t| t == 0) {
            return Err(Error::invalid("experiment.samples", t, "sample lengths >= 1"));
        }
        if self.trials == 0 {
            return Err(Error::invalid("experiment.trials", 0, "a whole number >= 1"));
        }
        if self.block == 0 {
            return Err(Error::invalid("experiment.block", 0, "a whole number >= 1"));
        }
        if !(self.condition_rho.is_finite() && self.condition_rho > 0.0) {
            return Err(Error::invalid("experiment.condition_rho", self.condition_rho, "a positive number (0.97)"));
        }
        crate::budget::check_threads(self.threads, "experiment.threads (--threads)")?;
        Ok(())
    }
}

/// `[data]`: a recorded trajectory instead of a true system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataSpec {
    /// CSV file, relative to the spec file's folder.
    pub path: String,
    /// Share of the record used for identification (default 0.7); the rest is held out.
    #[serde(default = "default_train_fraction")]
    pub train_fraction: f64,
    /// A CSV of the measured inputs `u` (one row per row of `path`, `m_u` columns), relative
    /// to the spec file's folder like `path`; absent: no input (or `input_columns`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<String>,
    /// Which columns of `path`'s CSV are inputs (0-based indices, or names of its header
    /// line); the other columns are the outputs. Absent: no input (or `inputs`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_columns: Option<Vec<ColumnSpec>>,
}

/// One entry of `data.input_columns`: a 0-based column index or a header name.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "a 0-based column index (a whole number >= 0) or a column name of the CSV's header (a string)"
)]
pub enum ColumnSpec {
    /// A 0-based column index.
    Index(usize),
    /// A name in the CSV's header line.
    Name(String),
}

impl fmt::Display for ColumnSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ColumnSpec::Index(i) => write!(f, "{i}"),
            ColumnSpec::Name(s) => write!(f, "{s:?}"),
        }
    }
}

fn default_train_fraction() -> f64 {
    0.7
}

impl DataSpec {
    /// Checks `train_fraction` is in `(0, 1)`, and the input keys: at most one of `inputs`
    /// and `input_columns`, the latter non-empty without repeats. (Whether the columns exist
    /// is for the front end that reads the file.)
    pub fn validate(&self) -> Result<()> {
        if !(self.train_fraction > 0.0 && self.train_fraction < 1.0) {
            return Err(Error::invalid(
                "data.train_fraction",
                self.train_fraction,
                "a number strictly between 0 and 1",
            ));
        }
        if let (Some(file), Some(_)) = (&self.inputs, &self.input_columns) {
            return Err(Error::invalid(
                "data.input_columns",
                format!("given with data.inputs = {file:?}"),
                "either data.inputs (a CSV of the inputs) or data.input_columns (columns of data.path), not both",
            ));
        }
        if let Some(columns) = &self.input_columns {
            if columns.is_empty() {
                return Err(Error::invalid(
                    "data.input_columns",
                    "[]",
                    "a non-empty list of column indices (0-based) or header names; leave the key out for no input",
                ));
            }
            for (i, c) in columns.iter().enumerate() {
                if columns[..i].contains(c) {
                    return Err(Error::invalid("data.input_columns", format!("{c} twice"), "each column at most once"));
                }
            }
        }
        Ok(())
    }

    /// Whether the recording has a measured input (`inputs` or `input_columns`).
    pub fn has_inputs(&self) -> bool {
        self.inputs.is_some() || self.input_columns.is_some()
    }
}

impl Spec {
    /// Checks the whole spec: exactly one of `[system]` and `[data]`, every table, and every
    /// point of the sweep.
    pub fn validate(&self) -> Result<()> {
        if self.sweep.is_empty() {
            return self.validate_point();
        }
        if self.data.is_some() {
            return Err(Error::invalid("sweep", "given with [data]", "a sweep over a simulated [system]"));
        }
        for (key, values) in &self.sweep {
            if values.is_empty() {
                return Err(Error::invalid(format!("sweep.{key}"), "[]", "a non-empty list of values"));
            }
        }
        // The points are built (and validated) one by one below: refuse an absurd product
        // before building any.
        let count = self.sweep.values().try_fold(1usize, |acc, v| acc.checked_mul(v.len()));
        if count.is_none_or(|c| c > crate::budget::MAX_SWEEP_POINTS) {
            let sizes: Vec<String> = self.sweep.values().map(|v| v.len().to_string()).collect();
            return Err(Error::invalid(
                "sweep",
                format!("{} points ({})", count.map_or("more than 2^64".into(), |c| c.to_string()), sizes.join(" x ")),
                format!("at most {} sweep points (the product of the lists' lengths)", crate::budget::MAX_SWEEP_POINTS),
            ));
        }
        for point in self.sweep_points() {
            // A value of the right kind may still be out of range: name it as the sweep's.
            self.at_point(&point)?.validate_point().map_err(|e| in_table("sweep", e))?;
        }
        Ok(())
    }

    /// The points of the sweep, in order: the Cartesian product of the value lists, keys in
    /// sorted order, the last key varying fastest; one empty point without a sweep.
    pub fn sweep_points(&self) -> Vec<SweepPoint> {
        let mut points = vec![SweepPoint::new()];
        for (key, values) in &self.sweep {
            points = points
                .into_iter()
                .flat_map(|p| {
                    values.iter().map(move |v| {
                        let mut q = p.clone();
                        q.insert(key.clone(), v.clone());
                        q
                    })
                })
                .collect();
        }
        points
    }

    /// The spec at one point of the sweep: each swept key set to its value, no `[sweep]`.
    /// Errors name the key (`sweep.robust.horizon`): unknown keys and values of the wrong kind.
    pub fn at_point(&self, point: &SweepPoint) -> Result<Spec> {
        let mut spec = Spec { sweep: BTreeMap::new(), ..self.clone() };
        for (key, value) in point {
            set_key(&mut spec, key, value)?;
        }
        Ok(spec)
    }

    fn validate_point(&self) -> Result<()> {
        match (&self.system, &self.data) {
            (Some(_), Some(_)) => {
                return Err(Error::invalid(
                    "data",
                    "given with [system]",
                    "either [system] (simulate) or [data] (a recording)",
                ))
            }
            (None, None) => {
                return Err(Error::invalid("system", "missing", "a [system] table, or a [data] table with a recording"))
            }
            (Some(sys), None) => {
                let model = sys.to_model()?;
                let truth = model.to_innovations().map_err(|e| in_table("system", e))?;
                assumption_1(&truth, sys.allow_unstable)?;
                self.identification.to_options(Some(truth.n()))?;
                if let Some(detrend) = &self.identification.detrend {
                    return Err(Error::invalid(
                        "identification.detrend",
                        format!("{detrend:?} with [system]"),
                        "no detrend key: it applies to recorded data ([data]) with inputs; a simulated trial \
                         starts from x_0 = 0 with a zero-mean input and has no mean to remove",
                    ));
                }
                self.identification.input_options(Detrend::None, truth.inputs() > 0, "[system] without B")?;
            }
            (None, Some(d)) => {
                d.validate()?;
                self.identification.to_options(None)?;
                if self.input.is_some() {
                    return Err(Error::invalid(
                        "input",
                        "given with [data]",
                        "no [input] table: a recording's input is data.inputs (a CSV) or data.input_columns",
                    ));
                }
                self.identification.input_options(
                    Detrend::Mean,
                    d.has_inputs(),
                    "[data] without data.inputs or data.input_columns",
                )?;
            }
        }
        self.robust.to_options()?;
        self.experiment.validate()
    }
}

/// Assumption 1 on the true system of a Monte Carlo run: `rho(A) < 1` (unless
/// `allow_unstable`: then the trials' `J` is infinite and the simulation may diverge),
/// `rho(A - K C) < 1` and `(A, C)` observable (the identified model is evaluated in the true
/// basis, aligned through the observability matrix).
fn assumption_1(truth: &InnovationsModel, allow_unstable: bool) -> Result<()> {
    let rho = truth.rho_a()?;
    if rho >= 1.0 && !allow_unstable {
        return Err(Error::invalid(
            "system.A",
            format!("a matrix with rho(A) = {rho:.6}"),
            "rho(A) < 1 (Assumption 1: the outputs of an unstable system grow without bound and no filter has a \
             finite error J); set `[system] allow_unstable = true` to run it anyway",
        ));
    }
    let rho = truth.rho_closed_loop()?;
    if rho >= 1.0 {
        return Err(Error::invalid(
            "system.K",
            format!("a gain with rho(A - K C) = {rho:.6}"),
            "rho(A - K C) < 1 (Assumption 1: K is the Kalman gain of a stable innovations form)",
        ));
    }
    if !truth.is_observable()? {
        return Err(Error::invalid(
            "system.C",
            "an output matrix with (A, C) unobservable",
            "(A, C) observable (Assumption 1: the identified model is aligned to the truth through O_f)",
        ));
    }
    Ok(())
}

/// Sets the dotted `key` of `spec` to `value` (a sweep point's entry).
fn set_key(spec: &mut Spec, key: &str, value: &SweepValue) -> Result<()> {
    let name = format!("sweep.{key}");
    let number = || value.as_f64().ok_or_else(|| Error::invalid(&name, value, "a number"));
    let whole = || -> Result<usize> {
        match value.as_f64() {
            Some(x) if x >= 0.0 && x.fract() == 0.0 && x < 1e15 => Ok(x as usize),
            _ => Err(Error::invalid(&name, value, "a whole number")),
        }
    };
    let text = || match value {
        SweepValue::Text(s) => Ok(s.clone()),
        SweepValue::Number(_) => Err(Error::invalid(&name, value, "a name (a string)")),
    };
    match key {
        "identification.order" => {
            spec.identification.order = Some(match value {
                SweepValue::Number(_) => OrderSpec::Fixed(whole()?),
                SweepValue::Text(s) => OrderSpec::Named(s.clone()),
            })
        }
        "identification.past" => spec.identification.past = whole()?,
        "identification.future" => spec.identification.future = whole()?,
        "identification.weighting" => spec.identification.weighting = text()?,
        "identification.noise" => spec.identification.noise = text()?,
        "identification.refine" => spec.identification.refine = text()?,
        "robust.regularization" => {
            spec.robust.regularization = match value {
                SweepValue::Number(c) => RegularizationSpec::Value(*c),
                SweepValue::Text(s) => RegularizationSpec::Named(s.clone()),
            }
        }
        "robust.horizon" => spec.robust.horizon = whole()?,
        "robust.on_infeasible" => spec.robust.on_infeasible = text()?,
        "robust.relax_factor" => spec.robust.relax_factor = number()?,
        "robust.solver" => spec.robust.solver = text()?,
        _ => return Err(Error::invalid(&name, "an unknown key", format!("one of {}", SWEEP_KEYS.join(", ")))),
    }
    Ok(())
}

/// `[system]`: innovations form (`A, C, K, R`) or noise form (`A, C, Q, R`, optional `S`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SystemSpec {
    /// State matrix.
    #[serde(rename = "A")]
    pub a: Rows,
    /// Output matrix.
    #[serde(rename = "C")]
    pub c: Rows,
    /// Kalman gain (innovations form).
    #[serde(rename = "K")]
    pub k: Option<Rows>,
    /// Innovation covariance (innovations form) or measurement noise covariance (noise form).
    #[serde(rename = "R")]
    pub r: Rows,
    /// Process noise covariance (noise form).
    #[serde(rename = "Q")]
    pub q: Option<Rows>,
    /// Cross covariance `E[w v']` (noise form; default 0).
    #[serde(rename = "S")]
    pub s: Option<Rows>,
    /// Simulate (and run the experiment on) a system with `rho(A) >= 1` (default false: an
    /// error, Assumption 1). Its trials' `J` is infinite, and a simulation that leaves the
    /// finite numbers still stops with an error.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub allow_unstable: bool,
    /// Input matrix (`n x m_u`): the system has a measured input, described by `[input]`.
    #[serde(rename = "B", default, skip_serializing_if = "Option::is_none")]
    pub b: Option<Rows>,
    /// Feedthrough (`m x m_u`; default 0; only with `B`).
    #[serde(rename = "D", default, skip_serializing_if = "Option::is_none")]
    pub d: Option<Rows>,
}

/// `[input]`: what drives the measured input `u` of a system with `B`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "lowercase")]
pub enum InputSpec {
    /// White Gaussian `u_k ~ N(0, covariance)`, i.i.d.
    White {
        /// `m_u x m_u`, symmetric positive semidefinite.
        covariance: Rows,
    },
    /// A pseudo-random binary sequence: each input column independently `+amplitude` or
    /// `-amplitude` with probability 1/2, redrawn every `period` samples (the clock period).
    Prbs {
        /// The level (default 1).
        #[serde(default = "one")]
        amplitude: f64,
        /// Clock period in samples (default 1).
        #[serde(default = "one_sample")]
        period: usize,
        /// Number of input columns `m_u` (default: the columns of `B`).
        #[serde(default)]
        columns: Option<usize>,
    },
    /// A recorded input (CSV, one row per time step, `m_u` columns); front ends read it and
    /// attach its values ([`InputSpec::attach_signal`]).
    File {
        /// The CSV path (relative to the spec file's folder; for a spec given as a Python dict,
        /// to the working directory).
        path: String,
        /// The FNV-1a hash of the signal's values ([`signal_hash`]), set when the front end
        /// attaches the file: it enters the spec's hash, so a run's identity covers the file's
        /// content. Given in a spec, it pins the file: a different content is an error.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        content_hash: Option<String>,
        /// The file's values (`rows x m_u`), attached by the front end; never serialised.
        #[serde(skip)]
        signal: Option<std::sync::Arc<Mat<f64>>>,
    },
}

/// The FNV-1a hash (16 hex digits) of a signal's values: its shape, then the bits of every
/// entry row by row. Two files with the same numbers in different formatting hash alike.
pub fn signal_hash(u: faer::MatRef<'_, f64>) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: [u8; 8]| {
        for b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    eat((u.nrows() as u64).to_le_bytes());
    eat((u.ncols() as u64).to_le_bytes());
    for i in 0..u.nrows() {
        for j in 0..u.ncols() {
            eat(u[(i, j)].to_bits().to_le_bytes());
        }
    }
    format!("{h:016x}")
}

fn one() -> f64 {
    1.0
}

fn one_sample() -> usize {
    1
}

/// The order key: a number or `"auto"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "a model order (a whole number >= 1) or \"auto\"")]
pub enum OrderSpec {
    /// A fixed order.
    Fixed(usize),
    /// `"auto"`.
    Named(String),
}

/// `[identification]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdentificationSpec {
    /// Model order; `None` means the true system's order (an error without `[system]`).
    pub order: Option<OrderSpec>,
    /// Past horizon `p` (default 5, the paper's experiment).
    pub past: usize,
    /// Future horizon `f` (default 5).
    pub future: usize,
    /// `"moesp"` (default) or `"identity"`.
    pub weighting: String,
    /// How `K, R` are obtained: `"covariance"` (default) or `"algorithm1"` (the paper's).
    pub noise: String,
    /// `"auto"` (default: prediction-error refinement from 100 counted output values per free
    /// parameter, at an order at most one above the one the canonical correlations support),
    /// `"pem"` (always) or `"none"` (the paper's).
    pub refine: String,
    /// With a measured input: estimate the feedthrough `D` (`None`: the default, true);
    /// false fixes `D = 0`. Given without an input it is an error. Not serialized when
    /// absent, so the canonical spec (and its hash) of output-only runs is unchanged.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub feedthrough: Option<bool>,
    /// With recorded data and a measured input: `"mean"` (`None`: the default) removes the
    /// training part's means of `y` and `u`, `"none"` leaves the data alone. An error with
    /// `[system]` or without an input. Not serialized when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub detrend: Option<String>,
    /// Identification on the outputs balanced per channel by powers of two
    /// ([`IdentifyOptions::balance_outputs`]; `None`: the default, true). Not serialized
    /// when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub balance_outputs: Option<bool>,
}

impl Default for IdentificationSpec {
    fn default() -> Self {
        let d = IdentifyOptions::with_order(Order::Auto);
        Self {
            order: None,
            past: d.past,
            future: d.future,
            weighting: d.weighting.to_string(),
            noise: d.noise.to_string(),
            refine: d.refine.to_string(),
            feedthrough: None,
            detrend: None,
            balance_outputs: None,
        }
    }
}

/// The `regularization` key: a number or `"auto"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, expecting = "a bound C (a number > 0) or \"auto\"")]
pub enum RegularizationSpec {
    /// A fixed bound `C`.
    Value(f64),
    /// `"auto"`: Theorem 3's admissible `C` on each identified model
    /// ([`crate::bounds::auto_regularization`]).
    Named(String),
}

/// `[robust]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobustSpec {
    /// Bound `C` on `||[Phi_w Phi_v]||_H2` (default 10, the paper's), or `"auto"`.
    pub regularization: RegularizationSpec,
    /// FIR horizon `T_h` (default 30).
    pub horizon: usize,
    /// `"error"`, `"relax"` (default) or `"ce"`.
    pub on_infeasible: String,
    /// Factor on `C_min` for the relax policy (default 2).
    pub relax_factor: f64,
    /// The solver of problem (7): `"structured"` (default) or `"clarabel"`. Not serialized
    /// when it is the default, so that the canonical spec (and its hash) of existing runs
    /// is unchanged.
    #[serde(skip_serializing_if = "is_default_solver")]
    pub solver: String,
}

fn is_default_solver(solver: &String) -> bool {
    *solver == SlsSolver::default().to_string()
}

impl Default for RobustSpec {
    fn default() -> Self {
        let d = RobustOptions::default();
        Self {
            regularization: RegularizationSpec::Value(d.regularization),
            horizon: d.horizon,
            on_infeasible: d.on_infeasible.to_string(),
            relax_factor: d.relax_factor,
            solver: d.solver.to_string(),
        }
    }
}

/// Prefixes the key named in an error (`A` becomes `system.A`).
fn in_table(table: &str, e: Error) -> Error {
    let key = |name: String| format!("{table}.{name}");
    match e {
        Error::Shape { name, expected, got } => Error::Shape { name: key(name), expected, got },
        Error::NonFinite { name, value, location } => Error::NonFinite { name: key(name), value, location },
        Error::NotSymmetric { name, i, j, difference } => Error::NotSymmetric { name: key(name), i, j, difference },
        Error::NotPositiveDefinite { name, min_eigenvalue } => {
            Error::NotPositiveDefinite { name: key(name), min_eigenvalue }
        }
        Error::NotPositiveSemidefinite { name, min_eigenvalue } => {
            Error::NotPositiveSemidefinite { name: key(name), min_eigenvalue }
        }
        Error::InvalidOption { name, value, expected } => Error::InvalidOption { name: key(name), value, expected },
        other => other,
    }
}

impl SystemSpec {
    /// The validated model; errors name the key (`system.K`, ...).
    pub fn to_model(&self) -> Result<SystemModel> {
        let m = |name: &str, rows: &Rows| mat_from_rows(name, rows);
        let build = || -> Result<SystemModel> {
            let (a, c, r) = (m("A", &self.a)?, m("C", &self.c)?, m("R", &self.r)?);
            let outs = c.nrows();
            let inputs = match (&self.b, &self.d) {
                (None, None) => None,
                (None, Some(_)) => return Err(Error::invalid("D", "given without B", "B (n x m_u) with D")),
                (Some(b), d) => {
                    let b = m("B", b)?;
                    let d = match d {
                        Some(d) => m("D", d)?,
                        None => Mat::zeros(outs, b.ncols()),
                    };
                    Some((b, d))
                }
            };
            match (&self.k, &self.q) {
                (Some(k), None) => {
                    if self.s.is_some() {
                        return Err(Error::invalid("S", "given with K", "S only in noise form (A, C, Q, R, S)"));
                    }
                    let model = InnovationsModel::new(a, c, m("K", k)?, r)?;
                    Ok(SystemModel::Innovations(match inputs {
                        Some((b, d)) => model.with_inputs(b, d)?,
                        None => model,
                    }))
                }
                (None, Some(q)) => {
                    let s = self.s.as_ref().map(|s| m("S", s)).transpose()?;
                    let model = NoiseModel::new(a, c, m("Q", q)?, r, s)?;
                    Ok(SystemModel::Noise(match inputs {
                        Some((b, d)) => model.with_inputs(b, d)?,
                        None => model,
                    }))
                }
                (Some(_), Some(_)) => Err(Error::invalid(
                    "K",
                    "given with Q",
                    "either K (innovations form: A, C, K, R) or Q (noise form: A, C, Q, R, S), not both",
                )),
                (None, None) => Err(Error::invalid(
                    "K",
                    "missing",
                    "K (innovations form: A, C, K, R) or Q (noise form: A, C, Q, R, optional S)",
                )),
            }
        };
        build().map_err(|e| in_table("system", e))
    }
}

impl InputSpec {
    /// Attaches the values of a `kind = "file"` input (read by a front end from `path`):
    /// every entry finite, at least one row; sets `content_hash` ([`signal_hash`]), or checks
    /// it against the one the spec pins. Errors name `input.path` / `input.content_hash`.
    pub fn attach_signal(&mut self, u: Mat<f64>) -> Result<()> {
        let InputSpec::File { path, content_hash, signal } = self else {
            return Err(Error::invalid("input.kind", "not \"file\"", "\"file\" to attach a signal to"));
        };
        if u.nrows() == 0 || u.ncols() == 0 {
            return Err(Error::invalid(
                "input.path",
                format!("{path:?} ({} x {})", u.nrows(), u.ncols()),
                "a CSV with at least one row and one column",
            ));
        }
        for j in 0..u.ncols() {
            for i in 0..u.nrows() {
                if !u[(i, j)].is_finite() {
                    return Err(Error::invalid(
                        "input.path",
                        format!("{path:?} (row {}, column {}: {})", i + 1, j + 1, u[(i, j)]),
                        "finite numbers only",
                    ));
                }
            }
        }
        let hash = signal_hash(u.as_ref());
        if let Some(pinned) = content_hash.as_ref().filter(|p| **p != hash) {
            return Err(Error::invalid(
                "input.content_hash",
                pinned.clone(),
                format!("the hash of {path:?} as it is now ({hash}): the file changed"),
            ));
        }
        *content_hash = Some(hash);
        *signal = Some(std::sync::Arc::new(u));
        Ok(())
    }

    /// The input for `samples` steps of a system with `inputs` input columns, from `seed`
    /// ([`crate::simulate::input_seed`] gives a stream distinct from the noise's). `File`
    /// inputs are read by the front ends: here they are an error.
    pub fn generate(&self, samples: usize, inputs: usize, seed: u64) -> Result<Mat<f64>> {
        use crate::simulate::{prbs_input, white_input};
        let build = || match self {
            InputSpec::White { covariance } => {
                white_input(mat_from_rows("covariance", covariance)?.as_ref(), samples, seed)
            }
            InputSpec::Prbs { amplitude, period, columns } => {
                let cols = columns.unwrap_or(inputs);
                if cols != inputs {
                    return Err(Error::invalid("columns", cols, format!("the {inputs} columns of system.B")));
                }
                prbs_input(*amplitude, *period, cols, samples, seed)
            }
            InputSpec::File { signal: Some(u), path, .. } => {
                if u.nrows() < samples {
                    return Err(Error::invalid(
                        "path",
                        format!("{path:?} ({} rows)", u.nrows()),
                        format!("a file of at least {samples} rows (one per sample)"),
                    ));
                }
                Ok(u.as_ref().subrows(0, samples).to_owned())
            }
            InputSpec::File { path, signal: None, .. } => Err(Error::invalid(
                "path",
                format!("{path:?} (not read)"),
                "a file the command line or Python front end has read (InputSpec::attach_signal)",
            )),
        };
        let u = build().map_err(|e| in_table("input", e))?;
        if u.ncols() != inputs {
            return Err(Error::Shape {
                name: "input.covariance".into(),
                expected: format!("{inputs} x {inputs} (m_u x m_u, the columns of system.B)"),
                got: format!("{} columns", u.ncols()),
            });
        }
        Ok(u)
    }
}

impl IdentificationSpec {
    /// The identification options; `default_order` fills a missing `order`.
    pub fn to_options(&self, default_order: Option<usize>) -> Result<IdentifyOptions> {
        let order = match &self.order {
            Some(OrderSpec::Fixed(n)) => format!("{n}").parse::<Order>(),
            Some(OrderSpec::Named(s)) => s.parse::<Order>(),
            None => default_order.map(Order::Fixed).ok_or_else(|| {
                Error::invalid("order", "missing", "a number or \"auto\" (there is no [system] to take it from)")
            }),
        };
        let build = || -> Result<IdentifyOptions> {
            let weighting: Weighting = self.weighting.parse()?;
            let noise: NoiseRoute = self.noise.parse()?;
            let refine: Refine = self.refine.parse()?;
            for (name, v) in [("past", self.past), ("future", self.future)] {
                if v == 0 {
                    return Err(Error::invalid(name, v, "a whole number >= 1"));
                }
            }
            Ok(IdentifyOptions {
                order: order.clone()?,
                past: self.past,
                future: self.future,
                weighting,
                noise,
                refine,
                balance_outputs: self.balance_outputs.unwrap_or(true),
            })
        };
        build().map_err(|e| in_table("identification", e))
    }
}

impl IdentificationSpec {
    /// The options of identification with measured inputs: `feedthrough` (default true) and
    /// `detrend` (default `default_detrend`), the initial state estimated. `has_inputs` says
    /// whether there is an input; without one, either key given is an error naming it and
    /// `without` (what the spec lacks), rather than ignored.
    pub fn input_options(&self, default_detrend: Detrend, has_inputs: bool, without: &str) -> Result<InputOptions> {
        if !has_inputs {
            let given = [("feedthrough", self.feedthrough.is_some()), ("detrend", self.detrend.is_some())];
            if let Some((key, _)) = given.iter().find(|(_, g)| *g) {
                return Err(Error::invalid(
                    format!("identification.{key}"),
                    format!("given for {without}"),
                    "the key left out: it applies only to identification with a measured input",
                ));
            }
        }
        let detrend = match &self.detrend {
            Some(d) => d.parse::<Detrend>().map_err(|e| in_table("identification", e))?,
            None => default_detrend,
        };
        Ok(InputOptions { feedthrough: self.feedthrough.unwrap_or(true), detrend, initial_state: true })
    }
}

impl RobustSpec {
    /// The robust design options, validated, and whether `regularization` is `"auto"`
    /// (then the options carry the default `C`, to be replaced per model).
    pub fn to_options(&self) -> Result<(RobustOptions, bool)> {
        let build = || -> Result<(RobustOptions, bool)> {
            let on_infeasible: InfeasiblePolicy = self.on_infeasible.parse()?;
            let solver: SlsSolver = self.solver.parse()?;
            let (regularization, auto) = match &self.regularization {
                RegularizationSpec::Value(c) => (*c, false),
                RegularizationSpec::Named(s) if s == "auto" => (RobustOptions::default().regularization, true),
                RegularizationSpec::Named(s) => {
                    return Err(Error::invalid("regularization", format!("{s:?}"), "a positive number or \"auto\""))
                }
            };
            let o = RobustOptions {
                regularization,
                horizon: self.horizon,
                on_infeasible,
                relax_factor: self.relax_factor,
                solver,
            };
            o.validate()?;
            crate::budget::check_horizon(self.horizon, "horizon")?;
            Ok((o, auto))
        };
        build().map_err(|e| in_table("robust", e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sys(k: Option<Rows>, q: Option<Rows>) -> SystemSpec {
        SystemSpec {
            a: vec![vec![0.5]],
            c: vec![vec![1.0]],
            k,
            r: vec![vec![1.0]],
            q,
            s: None,
            allow_unstable: false,
            b: None,
            d: None,
        }
    }

    #[test]
    fn forms_are_told_apart_and_mixed_forms_rejected() {
        assert!(matches!(sys(Some(vec![vec![0.1]]), None).to_model(), Ok(SystemModel::Innovations(_))));
        assert!(matches!(sys(None, Some(vec![vec![0.1]])).to_model(), Ok(SystemModel::Noise(_))));
        let e = sys(Some(vec![vec![0.1]]), Some(vec![vec![0.1]])).to_model().unwrap_err();
        assert!(e.to_string().contains("system.K"), "{e}");
        let e = sys(None, None).to_model().unwrap_err();
        assert!(e.to_string().contains("system.K"), "{e}");
    }

    #[test]
    fn errors_name_the_key() {
        let mut s = sys(Some(vec![vec![0.1, 0.2]]), None);
        let e = s.to_model().unwrap_err();
        assert!(e.to_string().contains("system.K"), "{e}");
        s.k = Some(vec![vec![0.1]]);
        s.r = vec![vec![-1.0]];
        let e = s.to_model().unwrap_err();
        assert!(e.to_string().contains("system.R"), "{e}");
        let id = IdentificationSpec { weighting: "pca".into(), ..Default::default() };
        let e = id.to_options(Some(3)).unwrap_err();
        assert!(e.to_string().contains("identification.weighting"), "{e}");
        let rb = RobustSpec { on_infeasible: "ignore".into(), ..Default::default() };
        assert!(rb.to_options().unwrap_err().to_string().contains("robust.on_infeasible"));
        let rb = RobustSpec { solver: "ipm".into(), ..Default::default() };
        let e = rb.to_options().unwrap_err().to_string();
        assert!(e.contains("robust.solver") && e.contains("clarabel"), "{e}");
        let rb = RobustSpec { solver: "clarabel".into(), ..Default::default() };
        assert_eq!(rb.to_options().unwrap().0.solver, SlsSolver::Clarabel);
        assert_eq!(RobustSpec::default().to_options().unwrap().0.solver, SlsSolver::Structured);
    }

    fn swept(sweep: &[(&str, Vec<SweepValue>)]) -> Spec {
        Spec {
            system: Some(sys(Some(vec![vec![0.1]]), None)),
            sweep: sweep.iter().map(|(k, v)| (k.to_string(), v.clone())).collect(),
            ..Default::default()
        }
    }

    #[test]
    fn a_sweep_is_the_cartesian_product_last_key_fastest() {
        use SweepValue::Number as N;
        let s = swept(&[
            ("robust.regularization", vec![N(2.0), N(5.0), N(10.0)]),
            ("identification.past", vec![N(5.0), N(10.0)]),
        ]);
        s.validate().unwrap();
        let pts = s.sweep_points();
        assert_eq!(pts.len(), 6);
        // Keys sorted: identification.past, then robust.regularization (fastest).
        assert_eq!(pts[0]["identification.past"], N(5.0));
        assert_eq!(pts[1]["robust.regularization"], N(5.0));
        assert_eq!(pts[3]["identification.past"], N(10.0));
        let at = s.at_point(&pts[5]).unwrap();
        assert_eq!((at.identification.past, at.robust.regularization.clone()), (10, RegularizationSpec::Value(10.0)));
        assert!(at.sweep.is_empty());
        assert_eq!(Spec::default().sweep_points(), vec![SweepPoint::new()]);
    }

    #[test]
    fn sweep_errors_name_the_key() {
        use SweepValue::{Number as N, Text as T};
        let e = |s: Spec| s.validate().unwrap_err().to_string();
        let msg = e(swept(&[("robust.regularisation", vec![N(2.0)])]));
        assert!(msg.contains("sweep.robust.regularisation") && msg.contains("robust.regularization"), "{msg}");
        let msg = e(swept(&[("identification.past", vec![])]));
        assert!(msg.contains("sweep.identification.past"), "{msg}");
        let msg = e(swept(&[("robust.horizon", vec![N(30.0), T("long".into())])]));
        assert!(msg.contains("sweep.robust.horizon") && msg.contains("whole number"), "{msg}");
        let msg = e(swept(&[("identification.future", vec![N(2.5)])]));
        assert!(msg.contains("sweep.identification.future"), "{msg}");
        let msg = e(swept(&[("robust.relax_factor", vec![T("big".into())])]));
        assert!(msg.contains("sweep.robust.relax_factor") && msg.contains("a number"), "{msg}");
        // A value of the right kind but out of range fails the point's own validation.
        let msg = e(swept(&[("identification.past", vec![N(0.0)])]));
        assert!(msg.contains("sweep.identification.past"), "{msg}");
        let msg = e(swept(&[("robust.regularization", vec![T("x".into())])]));
        assert!(msg.contains("sweep.robust.regularization"), "{msg}");
        swept(&[("robust.regularization", vec![N(5.0), T("auto".into())])]).validate().unwrap();
    }

    #[test]
    fn noise_route_and_refinement_keys() {
        let d = IdentificationSpec::default().to_options(Some(3)).unwrap();
        assert_eq!((d.noise, d.refine), (NoiseRoute::Covariance, Refine::Auto));
        let paper = IdentificationSpec { noise: "algorithm1".into(), refine: "none".into(), ..Default::default() };
        let o = paper.to_options(Some(3)).unwrap();
        assert_eq!((o.noise, o.refine), (NoiseRoute::Algorithm1, Refine::None));
        for (spec, key) in [
            (IdentificationSpec { noise: "n4sid".into(), ..Default::default() }, "identification.noise"),
            (IdentificationSpec { refine: "lm".into(), ..Default::default() }, "identification.refine"),
        ] {
            let e = spec.to_options(Some(3)).unwrap_err();
            assert!(e.to_string().contains(key), "{e}");
        }
    }

    #[test]
    fn system_inputs_and_the_input_table() {
        let spec: Spec = toml_like(
            r#"{"system": {"A": [[0.5]], "C": [[1.0]], "K": [[0.3]], "R": [[1.0]], "B": [[2.0]]},
                "input": {"kind": "prbs", "amplitude": 2.0, "period": 4}}"#,
        );
        let model = spec.system.as_ref().unwrap().to_model().unwrap();
        assert_eq!(model.inputs(), 1);
        let u = spec.input.as_ref().unwrap().generate(100, 1, 5).unwrap();
        assert!(u.col(0).iter().all(|v| v.abs() == 2.0));
        let white: Spec = toml_like(r#"{"input": {"kind": "white", "covariance": [[1.0, 0.0], [0.0, 1.0]]}}"#);
        let e = white.input.as_ref().unwrap().generate(10, 1, 0).unwrap_err();
        assert!(e.to_string().contains("input.covariance"), "{e}");
        let file: Spec = toml_like(r#"{"input": {"kind": "file", "path": "u.csv"}}"#);
        assert!(file.input.as_ref().unwrap().generate(10, 1, 0).is_err());
        let bad = serde_json::from_str::<Spec>(r#"{"input": {"kind": "sine"}}"#);
        assert!(bad.is_err());
        // An attached file gives its first rows; a short one names input.path.
        let mut attached = file.input.clone().unwrap();
        attached.attach_signal(Mat::from_fn(20, 1, |i, _| i as f64)).unwrap();
        assert_eq!(attached.generate(10, 1, 0).unwrap(), Mat::from_fn(10, 1, |i, _| i as f64));
        let e = attached.generate(30, 1, 0).unwrap_err();
        assert!(e.to_string().contains("input.path") && e.to_string().contains("20 rows"), "{e}");
        // The Monte Carlo experiment runs a PRBS input (issue 14), but it refuses the default
        // guarantees = true with any input rather than report bounds that do not apply.
        let e = crate::experiment::plan::plan(&spec).unwrap_err();
        assert!(e.to_string().contains("experiment.guarantees"), "{e}");
        let d_only: Spec =
            toml_like(r#"{"system": {"A": [[0.5]], "C": [[1.0]], "K": [[0.3]], "R": [[1.0]], "D": [[2.0]]}}"#);
        let e = d_only.system.as_ref().unwrap().to_model().unwrap_err();
        assert!(e.to_string().contains("system.D"), "{e}");
    }

    #[test]
    fn data_input_keys_and_the_feedthrough_and_detrend_keys() {
        let e = |json: &str| toml_like(json).validate().unwrap_err().to_string();
        let id = r#""identification": {"order": 2, "refine": "none""#;
        let ok = |json: &str| toml_like(json).validate().unwrap();
        ok(&format!(r#"{{"data": {{"path": "y.csv", "inputs": "u.csv"}}, {id}, "feedthrough": false}}}}"#));
        ok(&format!(r#"{{"data": {{"path": "y.csv", "input_columns": [1, "u"]}}, {id}, "detrend": "none"}}}}"#));
        for (json, needle) in [
            (
                r#"{"data": {"path": "y.csv", "inputs": "u.csv", "input_columns": [1]}}"#.to_string(),
                "data.input_columns",
            ),
            (r#"{"data": {"path": "y.csv", "input_columns": []}}"#.to_string(), "data.input_columns"),
            (r#"{"data": {"path": "y.csv", "input_columns": [1, 1]}}"#.to_string(), "1 twice"),
            (r#"{"data": {"path": "y.csv", "input_columns": ["u", "u"]}}"#.to_string(), "\"u\" twice"),
            (format!(r#"{{"data": {{"path": "y.csv"}}, {id}, "feedthrough": true}}}}"#), "identification.feedthrough"),
            (format!(r#"{{"data": {{"path": "y.csv"}}, {id}, "detrend": "mean"}}}}"#), "identification.detrend"),
            (
                format!(r#"{{"data": {{"path": "y.csv", "inputs": "u.csv"}}, {id}, "detrend": "linear"}}}}"#),
                "identification.detrend",
            ),
            (
                r#"{"data": {"path": "y.csv", "inputs": "u.csv"}, "input": {"kind": "file", "path": "u.csv"},
                    "identification": {"order": 2}}"#
                    .into(),
                "`input`",
            ),
            (
                r#"{"system": {"A": [[0.5]], "C": [[1.0]], "K": [[0.3]], "R": [[1.0]]},
                    "identification": {"feedthrough": false}}"#
                    .into(),
                "identification.feedthrough",
            ),
            (
                r#"{"system": {"A": [[0.5]], "C": [[1.0]], "K": [[0.3]], "R": [[1.0]], "B": [[1.0]]},
                    "identification": {"detrend": "mean"}}"#
                    .into(),
                "identification.detrend",
            ),
        ] {
            let msg = e(&json);
            assert!(msg.contains(needle), "{json}: {msg}");
        }
        // Absent keys are not serialized: output-only specs (and their hashes) are unchanged.
        let text = serde_json::to_string(&Spec::default()).unwrap();
        assert!(!text.contains("feedthrough") && !text.contains("detrend") && !text.contains("input"), "{text}");
        assert!(!text.contains("balance"), "{text}");
        // balance_outputs is read (default on), with or without an input.
        ok(&format!(r#"{{"data": {{"path": "y.csv"}}, {id}, "balance_outputs": false}}}}"#));
        ok(&format!(r#"{{"data": {{"path": "y.csv", "inputs": "u.csv"}}, {id}, "balance_outputs": false}}}}"#));
        let spec: Spec = toml_like(&format!(r#"{{"data": {{"path": "y.csv"}}, {id}, "balance_outputs": false}}}}"#));
        assert!(!spec.identification.to_options(None).unwrap().balance_outputs);
        assert!(
            IdentificationSpec { order: Some(OrderSpec::Fixed(2)), ..Default::default() }
                .to_options(None)
                .unwrap()
                .balance_outputs
        );
        let data: Spec = toml_like(r#"{"data": {"path": "y.csv"}}"#);
        assert_eq!(serde_json::to_string(&data.data).unwrap(), r#"{"path":"y.csv","train_fraction":0.7}"#);
        // The defaults: D estimated, the given default detrend.
        let o = IdentificationSpec::default().input_options(Detrend::Mean, true, "").unwrap();
        assert_eq!((o.feedthrough, o.detrend, o.initial_state), (true, Detrend::Mean, true));
        let off = IdentificationSpec { feedthrough: Some(false), detrend: Some("none".into()), ..Default::default() };
        let o = off.input_options(Detrend::Mean, true, "").unwrap();
        assert_eq!((o.feedthrough, o.detrend), (false, Detrend::None));
    }

    fn toml_like(json: &str) -> Spec {
        serde_json::from_str(json).unwrap()
    }
}
