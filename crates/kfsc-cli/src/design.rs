//! `kfsc design MODEL --method ce|robust|both`: the CE filter, the robust filter of
//! problem (7), or both, each embedding the model it was designed on.
//!
//! A filter's `kind` says what was designed: when `--on-infeasible ce` falls back, the file
//! holds the CE filter (`kind = "ce"`) with `robust_fallback` saying why. The robust flags
//! with `--method ce` are errors (they would be ignored), and problem (7)'s size is checked
//! against the memory budget before it is built.

use kfsc_core::bounds::auto_regularization;
use kfsc_core::budget::check_sls;
use kfsc_core::filter::{design_ce, design_robust, CeFilter, RobustFilter};
use kfsc_core::linalg::mat_to_rows;
use kfsc_core::sls::{InfeasiblePolicy, PolicyApplied, RobustOptions, SlsSolver, SolveStatus};

use crate::args::{DesignArgs, Method, PolicyArg, SolverArg};
use crate::error::{CliError, CliResult};
use crate::files::{
    json_text, read_model, write_output, CeDoc, FilterDoc, FilterFile, ModelDoc, RobustDoc, RobustFallbackDoc,
};

pub fn run(args: &DesignArgs) -> CliResult<()> {
    let origin = args.model.display().to_string();
    let doc = read_model(&args.model)?;
    let model = doc.to_model(&origin)?;
    if args.method == Method::Ce {
        let given = [
            ("--regularization", args.regularization.is_some()),
            ("--horizon", args.horizon.is_some()),
            ("--on-infeasible", args.on_infeasible.is_some()),
            ("--relax-factor", args.relax_factor.is_some()),
            ("--solver", args.solver.is_some()),
        ];
        if let Some((flag, _)) = given.iter().find(|(_, g)| *g) {
            return Err(CliError::input(format!(
                "{flag}: a robust design option, but --method ce designs only the CE filter; use --method robust or both"
            )));
        }
    }
    let defaults = RobustOptions::default();
    let text = args.regularization.as_deref().unwrap_or("10");
    let auto = text == "auto";
    let regularization = if auto {
        defaults.regularization
    } else {
        text.parse::<f64>()
            .map_err(|_| CliError::input(format!("--regularization {text:?}: expected a positive number or `auto`")))?
    };
    let mut options = RobustOptions {
        regularization,
        horizon: args.horizon.unwrap_or(defaults.horizon),
        on_infeasible: match args.on_infeasible.unwrap_or(PolicyArg::Relax) {
            PolicyArg::Error => InfeasiblePolicy::Error,
            PolicyArg::Relax => InfeasiblePolicy::Relax,
            PolicyArg::Ce => InfeasiblePolicy::Ce,
        },
        relax_factor: args.relax_factor.unwrap_or(defaults.relax_factor),
        solver: match args.solver {
            None => defaults.solver,
            Some(SolverArg::Structured) => SlsSolver::Structured,
            Some(SolverArg::Clarabel) => SlsSolver::Clarabel,
        },
    };
    options.validate().map_err(|e| CliError::core("options", e))?;
    if args.method != Method::Ce {
        check_sls(model.n(), model.m(), options.horizon, "--horizon").map_err(|e| CliError::core(&origin, e))?;
    }
    let mut rule = "fixed";
    if auto && args.method != Method::Ce {
        let a = auto_regularization(&model, &options)
            .map_err(|e| CliError::core(format!("{origin}: --regularization auto"), e))?;
        options.regularization = a.value;
        rule = a.rule.name();
    }
    let ce = || design_ce(&model).map_err(|e| CliError::core(format!("{origin}: CE filter"), e));
    let robust = || design_robust(&model, &options).map_err(|e| CliError::core(format!("{origin}: robust filter"), e));
    let file = match args.method {
        Method::Ce => FilterFile::One(Box::new(ce_doc(&ce()?, &doc))),
        Method::Robust => FilterFile::One(Box::new(robust_doc(&robust()?, &doc, rule))),
        Method::Both => FilterFile::Many { filters: vec![ce_doc(&ce()?, &doc), robust_doc(&robust()?, &doc, rule)] },
    };
    write_output(args.output.as_ref(), &json_text(&file))
}

/// The file form of a CE filter.
pub fn ce_doc(f: &CeFilter, model: &ModelDoc) -> FilterDoc {
    FilterDoc::Ce(ce_fields(f, model))
}

fn ce_fields(f: &CeFilter, model: &ModelDoc) -> CeDoc {
    CeDoc {
        gain: mat_to_rows(f.predictor.gain.as_ref()),
        used_riccati: f.used_riccati,
        rho_closed_loop: f.rho_closed_loop,
        model: model.clone(),
        robust_fallback: None,
    }
}

/// The file form of a robust design: the robust filter, or the CE filter it fell back to
/// (`kind = "ce"`, with `robust_fallback` saying why).
pub fn robust_doc(f: &RobustFilter, model: &ModelDoc, regularization_rule: &str) -> FilterDoc {
    if let (PolicyApplied::FellBackToCe, Some(ce)) = (&f.policy_applied, f.fallback.as_ref()) {
        let mut doc = ce_fields(ce, model);
        doc.robust_fallback = Some(RobustFallbackDoc {
            c_min: f.c_min,
            regularization: f.options.regularization,
            regularization_rule: regularization_rule.into(),
            horizon: f.options.horizon,
            reason: format!(
                "problem (7) is infeasible at C = {} (C_min = {}); --on-infeasible ce designed the CE filter",
                f.options.regularization, f.c_min
            ),
        });
        return FilterDoc::Ce(doc);
    }
    let sol = f.solution.as_ref();
    let rows = |v: &[faer::Mat<f64>]| v.iter().map(|m| mat_to_rows(m.as_ref())).collect::<Vec<_>>();
    FilterDoc::Robust(RobustDoc {
        phi_v: sol.map(|s| rows(&s.responses.phi_v)).unwrap_or_default(),
        phi_w: sol.map(|s| rows(&s.responses.phi_w)).unwrap_or_default(),
        objective: sol.map(|s| s.objective),
        response_norm: sol.map(|s| s.response_norm),
        c_min: f.c_min,
        regularization: f.options.regularization,
        regularization_rule: regularization_rule.into(),
        bound_used: sol.map(|s| s.regularization),
        horizon: f.options.horizon,
        status: match sol.map(|s| s.status) {
            Some(SolveStatus::Solved) => "solved",
            Some(SolveStatus::AlmostSolved) => "almost_solved",
            None => "not_run",
        }
        .into(),
        iterations: sol.map(|s| s.iterations),
        solver: sol.map(|s| s.solver.to_string()),
        policy_applied: match f.policy_applied {
            PolicyApplied::None => "none",
            PolicyApplied::Relaxed { .. } => "relax",
            PolicyApplied::FellBackToCe => "ce",
        }
        .into(),
        gain: f.fallback.as_ref().map(|ce| mat_to_rows(ce.predictor.gain.as_ref())),
        model: model.clone(),
    })
}
