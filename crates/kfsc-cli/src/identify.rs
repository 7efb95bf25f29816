//! `kfsc identify DATA... --order n|auto --past p --future f [--noise-route r] [--refine r]`:
//! Algorithm 1 on one or more trajectories, the chosen noise route and refinement; writes the
//! model JSON (and prints the singular values to stderr for `--order auto`, so that the user
//! can judge the choice, and the refinement's cost before and after for `--refine pem`).

use faer::MatRef;
use kfsc_core::identify::{NoiseRoute, Refine};
use kfsc_core::{IdentifyOptions, Order, Weighting};

use crate::args::{IdentifyArgs, NoiseRouteArg, RefineArg, WeightingArg};
use crate::error::{CliError, CliResult};
use crate::files::{json_text, read_csv_allow_missing, write_output, ModelDoc};

pub fn run(args: &IdentifyArgs) -> CliResult<()> {
    let order: Order = args.order.parse().map_err(|e| CliError::core("--order", e))?;
    let data = args.data.iter().map(|p| read_csv_allow_missing(p)).collect::<CliResult<Vec<_>>>()?;
    let views: Vec<MatRef<'_, f64>> = data.iter().map(|m| m.as_ref()).collect();
    kfsc_core::budget::check_identification(views[0].ncols(), args.past, args.future, "--past / --future")
        .map_err(|e| CliError::core("--past / --future", e))?;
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
        refine: match args.refine {
            RefineArg::Pem => Refine::Pem,
            RefineArg::None => Refine::None,
        },
    };
    let names: Vec<String> = args.data.iter().map(|p| p.display().to_string()).collect();
    // Missing values (empty cells, NaN): windows with one are dropped (issue 15).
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
    if let Some(sel) = &id.order_selection {
        eprintln!("kfsc: --order auto chose n = {} (Bauer's singular value criterion)", sel.order);
        eprintln!("  singular values of G^ W:  {}", fmt_list(&id.singular_values));
        eprintln!("  canonical correlations:   {}", fmt_list(&sel.canonical_correlations));
        eprintln!("  criterion for n = 1, ...: {}", fmt_list(&sel.criterion));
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
    }
    write_output(args.output.as_ref(), &json_text(&ModelDoc::from_identified(&id)))
}

fn fmt_list(v: &[f64]) -> String {
    v.iter().map(|x| format!("{x:.4e}")).collect::<Vec<_>>().join(" ")
}
