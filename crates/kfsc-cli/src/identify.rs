//! `kfsc identify DATA... --order n|auto --past p --future f [--noise-route r] [--refine r]
//! [--inputs U... [--no-feedthrough] [--detrend mean|none]]`:
//! Algorithm 1 on one or more trajectories, the chosen noise route and refinement; writes the
//! model JSON (and prints the singular values to stderr for `--order auto`, so that the user
//! can judge the choice, and the refinement's cost before and after for a refinement, or why `--refine auto` made none).
//!
//! With `--inputs` (one input CSV per output CSV) the identification is that of
//! [`kfsc_core::identify::inputs`]: PO-MOESP, `B, D` by least squares, `K, R` by the covariance
//! route. Its defaults differ from the output-only ones and are recorded in the model's
//! `inputs` entry: `--detrend mean` (the means of y and u are removed and stored as `y_mean`,
//! `u_mean`, which `kfsc filter` applies). The refinement's default is `auto`, as without
//! inputs (over `A, C, K, B, D`; recorded as `inputs.refine` with its report in
//! `inputs.refinement`).

use faer::MatRef;
use kfsc_core::identify::{identify_with_inputs, Detrend, InputOptions, InputReport, NoiseRoute, Refine};
use kfsc_core::linalg::mat_from_rows;
use kfsc_core::{IdentifiedModel, IdentifyOptions, InnovationsModel, Order, Weighting};
use serde::{Deserialize, Serialize};

use crate::args::{DetrendArg, IdentifyArgs, NoiseRouteArg, RefineArg, WeightingArg};
use crate::error::{CliError, CliResult};
use crate::files::{json_text, read_csv, read_csv_allow_missing, write_output, ModelDoc};

/// What identification with inputs recorded, as stored in `model.json` under `inputs`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputsDoc {
    /// `mean` or `none`.
    pub detrend: String,
    /// Output means removed before identification (added back to the predictions).
    pub y_mean: Vec<f64>,
    /// Input means removed before identification (subtracted from the inputs).
    pub u_mean: Vec<f64>,
    /// Whether `D` was estimated (false: fixed at 0).
    pub feedthrough: bool,
    /// The refinement applied: `pem` or `none` (the default `auto` resolved).
    pub refine: String,
    /// What the prediction-error refinement did (with `refine = pem`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refinement: Option<RefinementDoc>,
    /// The estimated initial state of each trajectory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_states: Option<Vec<Vec<f64>>>,
    /// The rank of the input's window covariance (`m_u (past + future)`).
    pub excitation_rank: usize,
    /// How `B, D` were estimated: `simulation` (the default, `rho(A^) < 1`) or
    /// `state_sequence` (`rho(A^) >= 1`). Files written before the key existed were all
    /// `simulation`, the only route then.
    #[serde(default = "simulation_route")]
    pub bd_route: String,
}

fn simulation_route() -> String {
    kfsc_core::identify::BdRoute::Simulation.to_string()
}

impl InputsDoc {
    /// The document of an identification's input report.
    pub fn from_report(r: &InputReport, id: &IdentifiedModel) -> Self {
        InputsDoc {
            detrend: r.detrend.to_string(),
            y_mean: r.y_mean.clone(),
            u_mean: r.u_mean.clone(),
            feedthrough: r.feedthrough,
            refine: id.applied_refinement().to_string(),
            refinement: id.refinement.as_ref().map(|r| RefinementDoc {
                iterations: r.iterations,
                cost_before: r.cost_before,
                cost_after: r.cost_after,
                log_det_before: r.log_det_before,
                log_det_after: r.log_det_after,
                converged: r.converged,
            }),
            initial_states: r.initial_states.clone(),
            excitation_rank: r.excitation_rank,
            bd_route: r.bd_route.to_string(),
        }
    }
}

/// The prediction-error refinement's report, as stored under `inputs.refinement`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefinementDoc {
    /// Accepted Levenberg-Marquardt steps.
    pub iterations: usize,
    /// The weighted mean square prediction error `V` at the start (`m` by its weight).
    pub cost_before: f64,
    /// `V` at the result, at most `cost_before`.
    pub cost_after: f64,
    /// `log det` of the residual covariance at the start.
    pub log_det_before: f64,
    /// `log det` of the residual covariance at the result.
    pub log_det_after: f64,
    /// Whether the loop stopped by its tolerance (rather than at the iteration cap).
    pub converged: bool,
}

/// The model of a document with its `B`, `D` (both or neither), and the recorded means
/// matching them in length.
pub fn with_input_matrices(model: InnovationsModel, doc: &ModelDoc, origin: &str) -> CliResult<InnovationsModel> {
    let core = |e| CliError::core(origin, e);
    let model = match (&doc.b, &doc.d) {
        (None, None) => model,
        (Some(b), Some(d)) => model
            .with_inputs(mat_from_rows("B", b).map_err(core)?, mat_from_rows("D", d).map_err(core)?)
            .map_err(core)?,
        _ => return Err(CliError::input(format!("{origin}: a model with inputs needs both `B` and `D`"))),
    };
    if let Some(inputs) = &doc.inputs {
        if inputs.y_mean.len() != model.m() || inputs.u_mean.len() != model.inputs() {
            return Err(CliError::input(format!(
                "{origin}: inputs.y_mean has {} entries and inputs.u_mean {}, expected m = {} and m_u = {}",
                inputs.y_mean.len(),
                inputs.u_mean.len(),
                model.m(),
                model.inputs()
            )));
        }
    }
    Ok(model)
}

pub fn run(args: &IdentifyArgs) -> CliResult<()> {
    let order: Order = args.order.parse().map_err(|e| CliError::core("--order", e))?;
    let with_inputs = !args.inputs.is_empty();
    if !with_inputs && (args.no_feedthrough || args.detrend.is_some()) {
        return Err(CliError::input("--no-feedthrough and --detrend apply to identification with --inputs"));
    }
    if with_inputs && args.inputs.len() != args.data.len() {
        return Err(CliError::input(format!(
            "--inputs: {} input files for {} output files; give one input file per output file, in the same order",
            args.inputs.len(),
            args.data.len()
        )));
    }
    // Missing values (empty cells, NaN) are accepted without inputs: windows with one are dropped
    // (issue 15). Identification with inputs needs complete records.
    let read = if with_inputs { read_csv } else { read_csv_allow_missing };
    let data = args.data.iter().map(|p| read(p)).collect::<CliResult<Vec<_>>>()?;
    let views: Vec<MatRef<'_, f64>> = data.iter().map(|m| m.as_ref()).collect();
    kfsc_core::budget::check_identification(views[0].ncols(), args.past, args.future, "--past / --future")
        .map_err(|e| CliError::core("--past / --future", e))?;
    let refine = match args.refine {
        Some(RefineArg::Auto) | None => Refine::Auto,
        Some(RefineArg::Pem) => Refine::Pem,
        Some(RefineArg::None) => Refine::None,
    };
    let opts = IdentifyOptions {
        order,
        past: args.past,
        future: args.future,
        weighting: match args.weighting {
            WeightingArg::Moesp => Weighting::Moesp,
            WeightingArg::Identity => Weighting::Identity,
        },
        noise: match args.noise_route {
            NoiseRouteArg::Covariance => NoiseRoute::Covariance,
            NoiseRouteArg::Algorithm1 => NoiseRoute::Algorithm1,
        },
        refine,
        balance_outputs: !args.no_balance,
    };
    let names: Vec<String> = args.data.iter().map(|p| p.display().to_string()).collect();
    let id = if with_inputs {
        let inputs = args.inputs.iter().map(|p| read_csv(p)).collect::<CliResult<Vec<_>>>()?;
        let input_views: Vec<MatRef<'_, f64>> = inputs.iter().map(|m| m.as_ref()).collect();
        let input_opts = InputOptions {
            feedthrough: !args.no_feedthrough,
            detrend: match args.detrend {
                Some(DetrendArg::Mean) | None => Detrend::Mean,
                Some(DetrendArg::None) => Detrend::None,
            },
            initial_state: true,
        };
        let all: Vec<String> = names
            .iter()
            .chain(&args.inputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>())
            .cloned()
            .collect();
        identify_with_inputs(&views, &input_views, &opts, &input_opts).map_err(|e| CliError::core(all.join(", "), e))?
    } else {
        let (id, gaps) =
            kfsc_core::identify::identify_with_gaps(&views, &opts).map_err(|e| CliError::core(names.join(", "), e))?;
        if gaps.rows_with_gaps > 0 {
            eprintln!(
                "kfsc: {} rows with missing values: kept {} of {} Hankel columns ({} complete segments)",
                gaps.rows_with_gaps,
                gaps.columns_kept,
                gaps.columns_total,
                gaps.segments.iter().map(Vec::len).sum::<usize>()
            );
        }
        id
    };
    if let Some(e) = &id.output_scales {
        eprintln!(
            "kfsc: identified on the outputs balanced by {} (model in the units given; --no-balance to turn off)",
            fmt_list(e)
        );
    }
    if let Some(sel) = &id.order_selection {
        eprintln!("kfsc: --order auto chose n = {} (Bauer's singular value criterion)", sel.order);
        eprintln!("  singular values of G^ W:  {}", fmt_list(&id.singular_values));
        eprintln!("  canonical correlations:   {}", fmt_list(&sel.canonical_correlations));
        eprintln!("  criterion for n = 1, ...: {}", fmt_list(&sel.criterion));
    }
    if let Some(a) = id.auto_refine.filter(|a| !a.refined) {
        let why = match a.supported_order {
            Some(supported) => format!(
                "order {} is more than {} above the order {supported} the canonical correlations support",
                id.model.n(),
                kfsc_core::identify::AUTO_EXCESS_ORDER
            ),
            None => format!(
                "{:.0} counted output values per free parameter, below {}",
                a.samples_per_parameter,
                kfsc_core::identify::AUTO_SAMPLES_PER_PARAMETER
            ),
        };
        eprintln!("kfsc: --refine auto: not refined ({why}; --refine pem to refine anyway)");
    }
    if let Some(r) = &id.refinement {
        eprintln!(
            "kfsc: --refine pem: {} iterations, cost {:.6e} -> {:.6e}, log det R {:.6e} -> {:.6e}{}",
            r.iterations,
            r.cost_before,
            r.cost_after,
            r.log_det_before,
            r.log_det_after,
            if r.converged { "" } else { " (stopped at the iteration cap)" }
        );
        if let Some(check) = r.check.filter(|c| !c.accepted) {
            eprintln!(
                "kfsc: kept the unrefined model: the refined predictor would add {:.3} (likelihood units) \
                 to the error under it, for an in-sample gain of {:.3} (more than {}x)",
                check.shift,
                check.gain,
                kfsc_core::identify::SHIFT_RATIO
            );
        }
    }
    write_output(args.output.as_ref(), &json_text(&ModelDoc::from_identified(&id)))
}

fn fmt_list(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.4e}")).collect::<Vec<_>>().join(" ")
}
