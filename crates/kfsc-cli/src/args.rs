//! Command-line arguments (clap derive), one struct per verb.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// Learn a Kalman filter for an unknown linear system from data.
#[derive(Debug, Parser)]
#[command(name = "kfsc", version, about, long_about = None)]
pub struct Cli {
    /// The verb.
    #[command(subcommand)]
    pub command: Command,
}

/// The verbs.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Print a system spec's innovations-form model with rho(A), rho(A-KC) and observability.
    Inspect(InspectArgs),
    /// Simulate a system spec; writes one CSV row per time step, one column per output.
    Simulate(SimulateArgs),
    /// Identify (A, C, K, R) from one or more output trajectories (Algorithm 1).
    Identify(IdentifyArgs),
    /// Design a filter (CE, robust, or both) from an identified model.
    Design(DesignArgs),
    /// Exact J_state and J_output of a filter against a true system spec.
    Evaluate(EvaluateArgs),
    /// Run a filter over data; writes the one-step output predictions.
    Filter(FilterArgs),
    /// The paper's guarantees for a system: constants, conditions and bounds over eps.
    Bounds(crate::bounds::BoundsArgs),
    /// The whole pipeline: simulate, identify, design both filters, evaluate and report;
    /// with several sample lengths and trials, the paper's Monte Carlo experiment.
    Run(RunArgs),
    /// Validate a spec without running it.
    Check(CheckArgs),
    /// Redraw a run's figures from its trials.jsonl.
    Plot(PlotArgs),
    /// Combine the folders of `kfsc run --shard i/k` into one run's report.
    Merge(MergeArgs),
    /// Validate a filter on held-out data: whiteness of its innovations (portmanteau test),
    /// NIS, fit percent of one-step and k-step predictions; JSON and figures.
    Validate(crate::validate::ValidateArgs),
    /// Forecast h steps after the data, with one and two sigma bands from the model.
    Forecast(crate::forecast::ForecastArgs),
    /// The order choice: singular values and canonical correlations with the rule's choice
    /// marked, beside AIC and BIC on the innovations' likelihood.
    Order(crate::order::OrderArgs),
}

/// `kfsc run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Spec (TOML); without one, the paper's example (examples/paper.toml) runs.
    pub spec: Option<PathBuf>,
    /// Sample lengths T, comma-separated (overrides [experiment] samples).
    #[arg(long)]
    pub samples: Option<String>,
    /// Monte Carlo trials per sample length.
    #[arg(long)]
    pub trials: Option<usize>,
    /// Base seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Worker threads (0: all cores); results do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Output folder (default ./kfsc-out/<spec name>/); `--out` is an alias.
    #[arg(short = 'o', long = "output", visible_alias = "out", value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Continue a killed run in --output, skipping the trials already in trials.jsonl.
    #[arg(long, conflicts_with = "force")]
    pub resume: bool,
    /// Start afresh in an --output that holds another run: remove that run's files (those in
    /// its manifest.json, and only those) first.
    #[arg(long)]
    pub force: bool,
    /// A recorded trajectory (CSV or .npy; `-` for stdin) in place of the spec's [system]; needs the model order
    /// (--order, or [identification] order in SPEC).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The measured inputs of the --data recording (CSV or .npy, one row per row of it), in
    /// place of the spec's [data] inputs / input_columns.
    #[arg(long, requires = "data", value_name = "U")]
    pub inputs: Option<PathBuf>,
    /// Model order n or `auto` (overrides [identification] order).
    #[arg(long)]
    pub order: Option<String>,
    /// Compute only the work units with index i modulo k (i/k, 0 <= i < k), writing their
    /// rows; combine the shards with `kfsc merge` (default --output: ./kfsc-out/<spec name>-shard-i-of-k/).
    #[arg(long, value_name = "i/k")]
    pub shard: Option<String>,
}

/// `kfsc merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Shard folders written by `kfsc run --shard i/k` (of one spec).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output folder (default ./kfsc-out/<spec name>/); must not be one of the DIRs; `--out`
    /// is an alias.
    #[arg(short = 'o', long = "output", visible_alias = "out", value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Replace another run in --output (its manifest's files only).
    #[arg(long)]
    pub force: bool,
}

/// `kfsc check`.
#[derive(Debug, Args)]
pub struct CheckArgs {
    /// Spec (TOML).
    pub spec: PathBuf,
}

/// `kfsc plot`.
#[derive(Debug, Args)]
pub struct PlotArgs {
    /// A run's output folder (with trials.jsonl and report.json).
    pub run_dir: PathBuf,
    /// Folder for the figures (default: RUN_DIR itself).
    #[arg(short, long, value_name = "DIR")]
    pub output: Option<PathBuf>,
}

/// `kfsc inspect`.
#[derive(Debug, Args)]
pub struct InspectArgs {
    /// System spec (TOML with a [system] table).
    pub spec: PathBuf,
    /// Write the JSON here instead of stdout.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// `kfsc simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// System spec (TOML with a [system] table).
    pub spec: PathBuf,
    /// Number of time steps T.
    #[arg(long)]
    pub samples: usize,
    /// Seed of the noise generator.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulate a system with rho(A) >= 1 (otherwise an error); the run still stops if the
    /// outputs leave the finite numbers.
    #[arg(long)]
    pub allow_unstable: bool,
    /// Output CSV, or .npy when the name ends in .npy (stdout when absent or `-`).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// For a system with B: write the input u the simulation used (CSV) here.
    #[arg(long)]
    pub inputs_out: Option<PathBuf>,
}

/// The weighting of the SVD step.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum WeightingArg {
    /// W = Sigma^{1/2}, the normalised past covariance's root (default).
    Moesp,
    /// W = I.
    Identity,
}

/// How `K, R` are obtained.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum NoiseRouteArg {
    /// Noise covariances of the estimated states' residuals, regular DARE (default).
    Covariance,
    /// Algorithm 1's K^ and R^ (the paper's).
    Algorithm1,
}

/// Refinement of the subspace estimate.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum RefineArg {
    /// Pem when N m >= 100 d (N the counted samples, m the outputs, d the free parameters),
    /// else none (default).
    Auto,
    /// Prediction-error minimisation over (A, C, K).
    Pem,
    /// None (the paper's).
    None,
}

/// Mean removal before identification with inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DetrendArg {
    /// Remove the means of y and u and record them in the model (default with --inputs).
    Mean,
    /// Leave the data alone.
    None,
}

/// `kfsc identify`.
#[derive(Debug, Args)]
pub struct IdentifyArgs {
    /// Output trajectories (CSV or .npy, one row per time step; `-` for stdin); several
    /// files are several trajectories of one system.
    #[arg(required = true)]
    pub data: Vec<PathBuf>,
    /// Model order n, or `auto` (Bauer's singular value criterion).
    #[arg(long)]
    pub order: String,
    /// Past horizon p.
    #[arg(long, default_value_t = 5)]
    pub past: usize,
    /// Future horizon f.
    #[arg(long, default_value_t = 5)]
    pub future: usize,
    /// Weighting of the SVD step.
    #[arg(long, value_enum, default_value_t = WeightingArg::Moesp)]
    pub weighting: WeightingArg,
    /// How K, R are obtained: the covariance route (state residuals, regular DARE) or
    /// Algorithm 1's K^, R^ (the paper's).
    #[arg(long, value_enum, default_value_t = NoiseRouteArg::Covariance)]
    pub noise_route: NoiseRouteArg,
    /// Refinement of the subspace estimate: prediction-error minimisation, or none (the paper's).
    /// Default auto: pem when the record holds at least 100 counted output values per free
    /// parameter and (without --inputs) the order is at most one above the order the
    /// canonical correlations support (--order auto's choice), else none (with --inputs: pem,
    /// over A, C, K, B, D).
    #[arg(long, value_enum)]
    pub refine: Option<RefineArg>,
    /// Identify on the outputs as given. By default they are balanced per channel by powers
    /// of two (each output's root mean square within a factor two of the largest output's)
    /// and the model is mapped back, so that it does not depend on their relative units; the
    /// factors are recorded as `output_scales`.
    #[arg(long)]
    pub no_balance: bool,
    /// Write the model JSON here instead of stdout.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Measured inputs (CSV, one row per time step, m_u columns): one file per output file,
    /// in the same order.
    #[arg(long, num_args = 1..)]
    pub inputs: Vec<PathBuf>,
    /// With --inputs: fix the feedthrough D = 0 (strictly proper plants).
    #[arg(long)]
    pub no_feedthrough: bool,
    /// With --inputs: mean removal (default mean).
    #[arg(long, value_enum)]
    pub detrend: Option<DetrendArg>,
}

/// Which filter to design.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// Certainty-equivalent Kalman filter.
    Ce,
    /// Robust filter of problem (7) (System Level Synthesis).
    Robust,
    /// Both, in one file.
    Both,
}

/// What to do when the robust bound is infeasible.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum PolicyArg {
    /// Fail, reporting C_min.
    Error,
    /// Solve at relax_factor * C_min (default).
    Relax,
    /// Fall back to the CE filter.
    Ce,
}

/// The solver of problem (7).
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SolverArg {
    /// Constrained Riccati recursion with a multiplier search (default): exact, linear in T_h.
    Structured,
    /// The explicit SOCP in Clarabel; refused above n (n + m) T_h = 200000.
    Clarabel,
}

/// `kfsc design`.
#[derive(Debug, Args)]
pub struct DesignArgs {
    /// Identified model (JSON written by `kfsc identify`).
    pub model: PathBuf,
    /// Which filter.
    #[arg(long, value_enum, default_value_t = Method::Ce)]
    pub method: Method,
    /// Bound C on ||[Phi_w Phi_v]||_H2 (robust; default 10), or `auto`: Theorem 3's
    /// admissible C = 2 (1 + ||K^||) ||(zI - A^ + K^ C^)^-1||_H2 on the model
    /// (relax_factor * C_min when rho(A^ - K^ C^) >= 1).
    #[arg(long)]
    pub regularization: Option<String>,
    /// FIR horizon T_h (robust; default 30, at most 100000).
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Policy when C < C_min (robust; default relax). With `ce` the file holds the CE filter
    /// (kind "ce") when the fallback is taken.
    #[arg(long, value_enum)]
    pub on_infeasible: Option<PolicyArg>,
    /// Factor applied to C_min by the relax policy (default 2).
    #[arg(long)]
    pub relax_factor: Option<f64>,
    /// Solver of problem (7) (robust; default structured). Both are verified identically.
    #[arg(long, value_enum)]
    pub solver: Option<SolverArg>,
    /// Write the filter JSON here instead of stdout.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
}

/// `kfsc evaluate`.
#[derive(Debug, Args)]
pub struct EvaluateArgs {
    /// The true system (TOML spec with a [system] table).
    pub spec: PathBuf,
    /// Filter JSON written by `kfsc design`.
    pub filter: PathBuf,
    /// Write the JSON here instead of stdout.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// With a [system] B and an empirical J (a file input, or --empirical): the length of the
    /// simulated run.
    #[arg(long, default_value_t = 200_000)]
    pub samples: usize,
    /// With an empirical J: the seed of the simulated run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// With a [system] B: the empirical J on one simulated run (--samples, --seed) even where
    /// an exact one exists (white and PRBS inputs).
    #[arg(long)]
    pub empirical: bool,
}

/// `kfsc filter`.
#[derive(Debug, Args)]
pub struct FilterArgs {
    /// Filter JSON written by `kfsc design` (with `--method both`, the first filter is used
    /// unless --kind says otherwise).
    pub filter: PathBuf,
    /// Data, CSV or .npy, one row per time step (`-` for stdin).
    pub data: PathBuf,
    /// With a file of several filters: which one.
    #[arg(long, value_enum)]
    pub kind: Option<KindArg>,
    /// Output CSV of the predictions y^_k, or .npy when the name ends in .npy (stdout when
    /// absent or `-`).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// The measured inputs (CSV, a row per row of DATA) of a filter designed on a model with
    /// inputs.
    #[arg(long)]
    pub inputs: Option<PathBuf>,
}

/// A filter's kind in a filter file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum KindArg {
    /// The CE filter.
    Ce,
    /// The robust filter.
    Robust,
}
