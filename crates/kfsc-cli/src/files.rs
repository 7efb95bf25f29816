//! Reading and writing the CLI's files: TOML specs, CSV or `.npy` data, model and filter
//! JSON. Every error names the file, and the line, key or value where it can.
//!
//! Data files are CSV ([`csv`]) or numpy's `.npy` ([`npy`]): a file is read as `.npy` when
//! its name ends in `.npy` or its bytes start with the `.npy` magic, and written as `.npy`
//! when its name ends in `.npy`. The path `-` is standard input when read and standard
//! output when written (CSV or JSON text; `.npy` on stdin is recognised by its magic).

mod csv;
mod npy;

use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};

use faer::{Mat, MatRef};
use kfsc_core::filter::{FirPredictor, Predictor, StaticPredictor};
use kfsc_core::identify::IdentifiedModel;
use kfsc_core::linalg::{mat_from_rows, mat_to_rows};
use kfsc_core::spec::{Rows, Spec};
use kfsc_core::InnovationsModel;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::{CliError, CliResult};

/// Most bytes read from standard input (a file's size bounds what is read from it).
const STDIN_LIMIT: u64 = 4 << 30;

/// Whether `path` is `-`: standard input or output.
fn is_std(path: &Path) -> bool {
    path.as_os_str() == "-"
}

/// How errors name `path`.
fn origin(path: &Path) -> String {
    if is_std(path) {
        "stdin".into()
    } else {
        path.display().to_string()
    }
}

/// The bytes of `path`, or of standard input for `-`.
fn read_bytes(path: &Path) -> CliResult<Vec<u8>> {
    let fail = |e: std::io::Error| CliError::input(format!("{}: cannot read: {e}", origin(path)));
    if !is_std(path) {
        return std::fs::read(path).map_err(fail);
    }
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut std::io::Read::take(std::io::stdin().lock(), STDIN_LIMIT + 1), &mut bytes)
        .map_err(fail)?;
    if bytes.len() as u64 > STDIN_LIMIT {
        return Err(CliError::input(format!("stdin: more than {} GiB; write the data to a file", STDIN_LIMIT >> 30)));
    }
    Ok(bytes)
}

fn read_text(path: &Path) -> CliResult<String> {
    String::from_utf8(read_bytes(path)?)
        .map_err(|_| CliError::input(format!("{}: cannot read: stream did not contain valid UTF-8", origin(path))))
}

/// Whether a data file is `.npy` by its name.
fn is_npy_name(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("npy"))
}

/// Reads and parses a TOML spec; unknown keys and type errors name the key and line.
pub fn read_spec(path: &Path) -> CliResult<Spec> {
    let text = read_text(path)?;
    toml::from_str(&text).map_err(|e| CliError::input(format!("{}: invalid spec: {e}", path.display())))
}

/// The true system of a spec, in innovations form (converted from noise form if needed).
pub fn read_system(path: &Path) -> CliResult<(Spec, kfsc_core::SystemModel, InnovationsModel)> {
    let spec = read_spec(path)?;
    let sys = spec.system.as_ref().ok_or_else(|| {
        CliError::input(format!("{}: missing [system] table (A, C, K, R or A, C, Q, R, S)", path.display()))
    })?;
    let model = sys.to_model().map_err(|e| CliError::core(path.display(), e))?;
    let inn = kfsc_core::spec::SystemSpec::innovations(&model).map_err(|e| CliError::core(path.display(), e))?;
    Ok((spec, model, inn))
}

/// Reads data, one row per time step: comma-separated numbers with one optional header row
/// ([`csv`]), or an `.npy` array ([`npy`]); `-` reads standard input.
pub fn read_csv(path: &Path) -> CliResult<Mat<f64>> {
    let bytes = read_bytes(path)?;
    let origin = origin(path);
    if is_npy_name(path) || bytes.starts_with(npy::MAGIC) {
        return npy::read_npy(&bytes, &origin);
    }
    let text = std::str::from_utf8(&bytes)
        .map_err(|_| CliError::input(format!("{origin}: cannot read: stream did not contain valid UTF-8")))?;
    csv::parse_csv(text, &origin, csv::Missing::Forbidden)
}

/// [`read_csv`], with the names of the CSV's header line (`None` without one, and for
/// `.npy`).
pub fn read_csv_with_header(path: &Path) -> CliResult<(Mat<f64>, Option<Vec<String>>)> {
    let bytes = read_bytes(path)?;
    let origin = origin(path);
    if is_npy_name(path) || bytes.starts_with(npy::MAGIC) {
        return Ok((npy::read_npy(&bytes, &origin)?, None));
    }
    let text = std::str::from_utf8(&bytes)
        .map_err(|_| CliError::input(format!("{origin}: cannot read: stream did not contain valid UTF-8")))?;
    Ok((csv::parse_csv(text, &origin, csv::Missing::Forbidden)?, csv::header_names(text)))
}

/// Writes a matrix as CSV, one row per line in shortest round-trip form, to `path` or to
/// stdout (`None` or `-`), streamed through a buffer (the text of a long trajectory is never
/// held whole); as `.npy` (float64, C order) when the name ends in `.npy`.
pub fn write_csv(path: Option<&PathBuf>, m: MatRef<'_, f64>) -> CliResult<()> {
    if path.is_some_and(|p| is_npy_name(p)) {
        return write_with(path, |w| npy::write_npy(w, m));
    }
    write_with(path, |w| {
        let mut line = String::with_capacity(24 * m.ncols());
        for i in 0..m.nrows() {
            line.clear();
            for j in 0..m.ncols() {
                if j > 0 {
                    line.push(',');
                }
                let _ = write!(line, "{}", m[(i, j)]);
            }
            line.push('\n');
            w.write_all(line.as_bytes())?;
        }
        Ok(())
    })
}

/// Writes `text` to `path`, or to stdout when `path` is `None` or `-`.
pub fn write_output(path: Option<&PathBuf>, text: &str) -> CliResult<()> {
    write_with(path, |w| w.write_all(text.as_bytes()))
}

/// Runs `body` on a buffered writer to `path` or stdout. A closed stdout (`kfsc ... | head`)
/// ends the process quietly with status 0, as `rg` does; any other failure names the file.
fn write_with(path: Option<&PathBuf>, body: impl FnOnce(&mut dyn Write) -> std::io::Result<()>) -> CliResult<()> {
    match path.filter(|p| !is_std(p)) {
        Some(p) => {
            let fail = |e: std::io::Error| CliError::input(format!("{}: cannot write: {e}", p.display()));
            let mut w = std::io::BufWriter::new(std::fs::File::create(p).map_err(fail)?);
            body(&mut w).and_then(|_| w.flush()).map_err(fail)
        }
        None => {
            let stdout = std::io::stdout();
            let mut w = std::io::BufWriter::new(stdout.lock());
            match body(&mut w).and_then(|_| w.flush()) {
                Ok(()) => Ok(()),
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
                Err(e) => Err(CliError::input(format!("stdout: cannot write: {e}"))),
            }
        }
    }
}

/// Pretty JSON with a final newline.
pub fn json_text(v: &impl Serialize) -> String {
    let mut s = serde_json::to_string_pretty(v).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"));
    s.push('\n');
    s
}

/// A number for JSON: infinite values become the string `"inf"` (JSON has no infinity).
pub fn number(x: f64) -> Value {
    if x.is_infinite() {
        Value::String(if x > 0.0 { "inf" } else { "-inf" }.into())
    } else {
        serde_json::Number::from_f64(x).map_or(Value::String("nan".into()), Value::Number)
    }
}

/// An identified (or hand-written) model as stored in `model.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelDoc {
    /// `A^`.
    #[serde(rename = "A")]
    pub a: Rows,
    /// `C^`.
    #[serde(rename = "C")]
    pub c: Rows,
    /// `K^`.
    #[serde(rename = "K")]
    pub k: Rows,
    /// `R^`.
    #[serde(rename = "R")]
    pub r: Rows,
    /// All singular values of `G^ W`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub singular_values: Option<Vec<f64>>,
    /// `O^_f`, which aligns the model with a true system in evaluation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observability: Option<Rows>,
    /// Past horizon.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub past: Option<usize>,
    /// Future horizon.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub future: Option<usize>,
    /// Weighting.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weighting: Option<String>,
    /// Outputs used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<usize>,
    /// Regression columns.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub columns: Option<usize>,
    /// `"true"` for a model in the true state basis (S = I in evaluation).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub basis: Option<String>,
    /// Canonical correlations and criterion, when the order was `auto`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub order_selection: Option<OrderSelectionDoc>,
    /// `B^` (`n x m_u`), for a model with measured inputs.
    #[serde(rename = "B", default, skip_serializing_if = "Option::is_none")]
    pub b: Option<Rows>,
    /// `D^` (`m x m_u`), for a model with measured inputs.
    #[serde(rename = "D", default, skip_serializing_if = "Option::is_none")]
    pub d: Option<Rows>,
    /// What identification with inputs recorded: the means removed, feedthrough, refinement.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inputs: Option<crate::identify::InputsDoc>,
    /// The refinement an output-only identification applied, `"pem"` or `"none"` (with
    /// inputs it is `inputs.refine`); absent from hand-written models and older files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refine: Option<String>,
    /// What `--refine auto` (the default) decided; absent when `--refine` was explicit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub auto_refine: Option<AutoRefineDoc>,
    /// The power-of-two factors the outputs were multiplied by for identification (the model
    /// is in the units given); absent when they were used as given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output_scales: Option<Vec<f64>>,
}

/// `--refine auto`'s decision.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AutoRefineDoc {
    /// Counted output values per free parameter of the refinement, `N m / d`.
    pub samples_per_parameter: f64,
    /// The order `a` the canonical correlations support (`--order auto`'s choice), when the
    /// order test was made (output-only data past the threshold); absent otherwise and from
    /// older files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supported_order: Option<usize>,
    /// Whether PEM ran: the threshold reached (100 without inputs) and `n <= a + 1`.
    pub refined: bool,
}

/// How `--order auto` chose.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OrderSelectionDoc {
    /// The rule.
    pub rule: String,
    /// Canonical correlations between future and past.
    pub canonical_correlations: Vec<f64>,
    /// Criterion for n = 1, 2, ...
    pub criterion: Vec<f64>,
    /// The chosen order.
    pub order: usize,
}

impl ModelDoc {
    /// The document of an identification result.
    pub fn from_identified(id: &IdentifiedModel) -> Self {
        let m = &id.model;
        ModelDoc {
            a: mat_to_rows(m.a()),
            c: mat_to_rows(m.c()),
            k: mat_to_rows(m.k()),
            r: mat_to_rows(m.r()),
            singular_values: Some(id.singular_values.clone()),
            observability: Some(mat_to_rows(id.observability.as_ref())),
            past: Some(id.past),
            future: Some(id.future),
            weighting: Some(id.weighting.to_string()),
            samples: Some(id.samples),
            columns: Some(id.columns),
            basis: None,
            order_selection: id.order_selection.as_ref().map(|s| OrderSelectionDoc {
                rule: "Bauer's singular value criterion: argmin_n c_{n+1}^2 + 2 n m log(N)/N".into(),
                canonical_correlations: s.canonical_correlations.clone(),
                criterion: s.criterion.clone(),
                order: s.order,
            }),
            b: (m.inputs() > 0).then(|| mat_to_rows(m.b())),
            d: (m.inputs() > 0).then(|| mat_to_rows(m.d())),
            inputs: id.inputs.as_ref().map(|r| crate::identify::InputsDoc::from_report(r, id)),
            refine: id.inputs.is_none().then(|| id.applied_refinement().to_string()),
            auto_refine: id.auto_refine.map(|a| AutoRefineDoc {
                samples_per_parameter: a.samples_per_parameter,
                supported_order: a.supported_order,
                refined: a.refined,
            }),
            output_scales: id.output_scales.clone(),
        }
    }

    /// The validated model; `origin` names the file in errors.
    pub fn to_model(&self, origin: &str) -> CliResult<InnovationsModel> {
        let m = |name: &str, rows: &Rows| mat_from_rows(name, rows).map_err(|e| CliError::core(origin, e));
        let model = InnovationsModel::new(m("A", &self.a)?, m("C", &self.c)?, m("K", &self.k)?, m("R", &self.r)?)
            .map_err(|e| CliError::core(origin, e))?;
        crate::identify::with_input_matrices(model, self, origin)
    }

    /// `O^_f`, if the model carries it.
    pub fn observability(&self, origin: &str) -> CliResult<Option<Mat<f64>>> {
        self.observability
            .as_ref()
            .map(|o| mat_from_rows("observability", o).map_err(|e| CliError::core(origin, e)))
            .transpose()
    }
}

/// Reads `model.json`.
pub fn read_model(path: &Path) -> CliResult<ModelDoc> {
    let text = read_text(path)?;
    serde_json::from_str(&text).map_err(|e| CliError::input(format!("{}: invalid model file: {e}", path.display())))
}

fn fixed_rule() -> String {
    "fixed".into()
}

/// One filter as stored in `filter.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum FilterDoc {
    /// The certainty-equivalent filter.
    Ce(CeDoc),
    /// The robust (FIR) filter.
    Robust(RobustDoc),
}

/// The CE filter's file form.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CeDoc {
    /// `L_CE` (`n x m`).
    pub gain: Rows,
    /// Whether the Riccati equation was solved (`rho(A^ - K^ C^) >= 1`).
    pub used_riccati: bool,
    /// `rho(A^ - L C^)`.
    pub rho_closed_loop: f64,
    /// The model the filter was designed on.
    pub model: ModelDoc,
    /// Present when a robust design fell back to this filter (`--on-infeasible ce`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robust_fallback: Option<RobustFallbackDoc>,
}

/// Why a robust design gave the CE filter.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RobustFallbackDoc {
    /// Least achievable bound of problem (7).
    pub c_min: f64,
    /// The requested bound C.
    pub regularization: f64,
    /// `fixed`, `theorem3` or `relaxed_c_min`.
    pub regularization_rule: String,
    /// FIR horizon.
    pub horizon: usize,
    /// In words.
    pub reason: String,
}

/// The robust filter's file form.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RobustDoc {
    /// `Phi_v,t`, t = 1 .. T_h (empty after a CE fallback).
    pub phi_v: Vec<Rows>,
    /// `Phi_w,t`, t = 1 .. T_h (empty after a CE fallback).
    pub phi_w: Vec<Rows>,
    /// `||Phi_w K^ + Phi_v||_H2` (null after a CE fallback).
    pub objective: Option<f64>,
    /// `||[Phi_w Phi_v]||_H2` (null after a CE fallback).
    pub response_norm: Option<f64>,
    /// Least achievable bound.
    pub c_min: f64,
    /// The requested bound C (the value `auto` chose, with `regularization_rule`).
    pub regularization: f64,
    /// `fixed`, or for `--regularization auto`: `theorem3` or `relaxed_c_min`.
    #[serde(default = "fixed_rule")]
    pub regularization_rule: String,
    /// The bound the SOCP was solved at (differs from C when relaxed).
    pub bound_used: Option<f64>,
    /// FIR horizon.
    pub horizon: usize,
    /// Solver status: `solved`, `almost_solved` (a warning), or `not_run` after a fallback.
    pub status: String,
    /// Solver iterations.
    pub iterations: Option<u32>,
    /// The solver of problem (7): `structured` or `clarabel` (absent after a fallback, and in
    /// files written before the choice existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver: Option<String>,
    /// `none`, `relax` or `ce`.
    pub policy_applied: String,
    /// The static gain used after a CE fallback.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<Rows>,
    /// The model the filter was designed on.
    pub model: ModelDoc,
}

impl FilterDoc {
    /// The kind as written in files.
    pub fn kind(&self) -> &'static str {
        match self {
            FilterDoc::Ce(_) => "ce",
            FilterDoc::Robust(_) => "robust",
        }
    }

    /// The embedded model document.
    pub fn model(&self) -> &ModelDoc {
        match self {
            FilterDoc::Ce(d) => &d.model,
            FilterDoc::Robust(d) => &d.model,
        }
    }

    /// The predictor the filter defines; `origin` names the file in errors.
    pub fn predictor(&self, origin: &str) -> CliResult<Predictor> {
        let model = self.model().to_model(origin)?;
        let mat = |name: &str, rows: &Rows| mat_from_rows(name, rows).map_err(|e| CliError::core(origin, e));
        let shape_err = |what: &str, got: &Mat<f64>| {
            CliError::input(format!(
                "{origin}: `{what}` has shape {} x {}, expected {} x {} (n x m of the embedded model)",
                got.nrows(),
                got.ncols(),
                model.n(),
                model.m()
            ))
        };
        let static_pred = |rows: &Rows| -> CliResult<Predictor> {
            let gain = mat("gain", rows)?;
            if gain.nrows() != model.n() || gain.ncols() != model.m() {
                return Err(shape_err("gain", &gain));
            }
            Ok(Predictor::Static(StaticPredictor {
                a: model.a().to_owned(),
                c: model.c().to_owned(),
                gain,
                b: model.b().to_owned(),
                d: model.d().to_owned(),
            }))
        };
        match self {
            FilterDoc::Ce(d) => static_pred(&d.gain),
            FilterDoc::Robust(d) => match (&d.gain, d.phi_v.is_empty()) {
                (Some(g), true) => static_pred(g),
                (None, false) => {
                    // Evaluating and running a FIR filter takes time growing with T_h.
                    kfsc_core::budget::check_horizon(d.phi_v.len(), "phi_v (the FIR horizon)")
                        .map_err(|e| CliError::core(origin, e))?;
                    let phi_v = d
                        .phi_v
                        .iter()
                        .map(|rows| {
                            let p = mat("phi_v", rows)?;
                            if p.nrows() != model.n() || p.ncols() != model.m() {
                                return Err(shape_err("phi_v", &p));
                            }
                            Ok(p)
                        })
                        .collect::<CliResult<Vec<_>>>()?;
                    let input_taps = crate::filter::input_taps(&model, &d.phi_w, &phi_v, origin)?;
                    Ok(Predictor::Fir(FirPredictor {
                        c: model.c().to_owned(),
                        phi_v,
                        input_taps,
                        d: model.d().to_owned(),
                    }))
                }
                _ => Err(CliError::input(format!(
                    "{origin}: a robust filter needs either `phi_v` (FIR) or, after a CE fallback, `gain` with empty `phi_v`"
                ))),
            },
        }
    }
}

/// A filter file: one filter, or `{"filters": [...]}` from `--method both`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
pub enum FilterFile {
    /// Several filters.
    Many {
        /// The filters.
        filters: Vec<FilterDoc>,
    },
    /// One filter.
    One(Box<FilterDoc>),
}

impl FilterFile {
    /// The filters in the file, in order.
    pub fn filters(&self) -> Vec<&FilterDoc> {
        match self {
            FilterFile::Many { filters } => filters.iter().collect(),
            FilterFile::One(f) => vec![f.as_ref()],
        }
    }
}

/// Reads `filter.json`.
pub fn read_filters(path: &Path) -> CliResult<FilterFile> {
    let text = read_text(path)?;
    let file: FilterFile = serde_json::from_str(&text).map_err(|e| {
        CliError::input(format!(
            "{}: invalid filter file ({e}); expected the output of `kfsc design`: an object with `kind` = \"ce\" | \"robust\", or {{\"filters\": [...]}}",
            path.display()
        ))
    })?;
    if file.filters().is_empty() {
        return Err(CliError::input(format!("{}: `filters` is empty", path.display())));
    }
    Ok(file)
}

/// Reads comma-separated data like [`read_csv`], except that an empty cell or `NaN` (any
/// case) means "not observed" and is read as NaN; in a one-column file an empty line between
/// data rows is a missing value (trailing empty lines are ignored). Infinite values stay an
/// error.
pub fn read_csv_allow_missing(path: &Path) -> CliResult<Mat<f64>> {
    let bytes = read_bytes(path)?;
    let origin = origin(path);
    if is_npy_name(path) || bytes.starts_with(npy::MAGIC) {
        return npy::read_npy_allow_missing(&bytes, &origin);
    }
    let text = std::str::from_utf8(&bytes)
        .map_err(|_| CliError::input(format!("{origin}: cannot read: stream did not contain valid UTF-8")))?;
    csv::parse_csv(text, &origin, csv::Missing::Allowed)
}
