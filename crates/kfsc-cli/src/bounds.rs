//! `kfsc bounds SYSTEM.toml [--eps 0.001,0.01,0.1] [--past p --future f]`: the paper's
//! guarantees for a true system. The constants of Theorems 1, 3 and 10 (`tau`, the system
//! norms, `C_KF`, `C_ID` of (31) for the horizons), then Theorem 1's condition and bound and
//! Theorem 3's conditions and bound (9) as a table over parameter errors
//! `eps_A = eps_C = eps_K = eps_R = eps`. The table goes to stdout; `-o FILE` also writes the
//! JSON, and `--json` prints the JSON instead of the table.

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;
use kfsc_core::bounds::{
    c_id, constants, theorem1, theorem3, Constants, IdentificationConstant, ParameterErrors, Theorem1, Theorem3,
};
use serde_json::{json, Value};

use crate::error::{CliError, CliResult};
use crate::files::{json_text, number, read_system, write_output};

/// `kfsc bounds`.
#[derive(Debug, Args)]
pub struct BoundsArgs {
    /// System spec (TOML with a [system] table).
    pub spec: PathBuf,
    /// Parameter errors eps (eps_A = eps_C = eps_K = eps_R = eps), comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [0.001, 0.01, 0.1])]
    pub eps: Vec<f64>,
    /// Past horizon p of C_ID (default: the spec's [identification] past).
    #[arg(long)]
    pub past: Option<usize>,
    /// Future horizon f of C_ID (default: the spec's [identification] future).
    #[arg(long)]
    pub future: Option<usize>,
    /// The regularization C at which Theorem 3 is evaluated (default: its smallest
    /// admissible C, 2 (1 + ||K||) ||R_{A-KC}||_H2).
    #[arg(long)]
    pub regularization: Option<f64>,
    /// Also write the JSON here.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Print the JSON on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Everything the verb reports.
struct Report {
    spec: String,
    n: usize,
    m: usize,
    constants: Constants,
    c_id: IdentificationConstant,
    regularization: f64,
    spec_regularization: f64,
    rows: Vec<(f64, Theorem1, Theorem3)>,
}

pub fn run(args: &BoundsArgs) -> CliResult<()> {
    let report = compute(args)?;
    let doc = to_json(&report);
    if let Some(path) = &args.output {
        write_output(Some(path), &json_text(&doc))?;
    }
    if args.json {
        write_output(None, &json_text(&doc))
    } else {
        write_output(None, &table(&report))
    }
}

fn compute(args: &BoundsArgs) -> CliResult<Report> {
    let origin = args.spec.display().to_string();
    let (spec, _, truth) = read_system(&args.spec)?;
    let core = |what: &str| {
        let context = format!("{origin}: {what}");
        move |e| CliError::core(&context, e)
    };
    if args.eps.is_empty() {
        return Err(CliError::input("--eps: give at least one parameter error"));
    }
    if let Some(bad) = args.eps.iter().find(|e| !(e.is_finite() && **e >= 0.0)) {
        return Err(CliError::input(format!("--eps: {bad} is not a finite number >= 0")));
    }
    let past = args.past.unwrap_or(spec.identification.past);
    let future = args.future.unwrap_or(spec.identification.future);
    kfsc_core::budget::check_c_id(truth.m(), past, future, "--past / --future")
        .map_err(|e| CliError::core(&origin, e))?;
    let k = constants(&truth).map_err(core("the true system's constants"))?;
    let id = c_id(&truth, past, future).map_err(core("C_ID (31)"))?;
    let (spec_options, spec_auto) = spec.robust.to_options().map_err(core("[robust]"))?;
    // With "auto", C on the true model is Theorem 3's admissible C.
    let spec_regularization = if spec_auto { k.c_admissible } else { spec_options.regularization };
    let regularization = args.regularization.unwrap_or(k.c_admissible);
    if !(regularization.is_finite() && regularization > 0.0) {
        return Err(CliError::input(format!("--regularization: {regularization} is not a positive finite number")));
    }
    let rows = args
        .eps
        .iter()
        .map(|&e| {
            let eps = ParameterErrors::uniform(e);
            let t1 = theorem1(&k, &eps).map_err(core("Theorem 1"))?;
            let t3 = theorem3(&k, &eps, regularization).map_err(core("Theorem 3"))?;
            Ok((e, t1, t3))
        })
        .collect::<CliResult<Vec<_>>>()?;
    Ok(Report {
        spec: origin,
        n: truth.n(),
        m: truth.m(),
        constants: k,
        c_id: id,
        regularization,
        spec_regularization,
        rows,
    })
}

fn to_json(r: &Report) -> Value {
    let k = &r.constants;
    let id = &r.c_id;
    let rows: Vec<Value> = r
        .rows
        .iter()
        .map(|(eps, t1, t3)| {
            json!({
                "eps": number(*eps),
                "theorem1": {
                    "rho": number(t1.rho),
                    "tau": number(t1.tau),
                    "closed_loop_perturbation": number(t1.closed_loop_perturbation),
                    "lhs": number(t1.lhs),
                    "rhs": number(t1.rhs),
                    "margin": number(t1.margin),
                    "holds": t1.holds,
                    "c_bar": number(t1.c_bar),
                    "bound": number(t1.bound),
                },
                "theorem3": {
                    "regularization": number(t3.regularization),
                    "regularization_admissible": t3.regularization_admissible,
                    "condition8_lhs": number(t3.lhs),
                    "condition8_margin": number(t3.margin),
                    "condition8_holds": t3.condition8_holds,
                    "holds": t3.holds,
                    "bound": number(t3.bound),
                },
            })
        })
        .collect();
    json!({
        "spec": r.spec,
        "n": r.n,
        "m": r.m,
        "errors": "eps_A = eps_C = eps_K = eps_R = eps (spectral norms, true basis)",
        "constants": {
            "rho_A": number(k.rho_a),
            "rho_A_minus_KC": number(k.rho_closed_loop),
            "norm_C": number(k.norm_c),
            "norm_K": number(k.norm_k),
            "norm_R_sqrt": number(k.norm_r_sqrt),
            "tau_rho": number(k.tau_gap.rho),
            "tau": number(k.tau_gap.tau),
            "tau_peak": k.tau_gap.peak,
            "tau_over_gap": number(k.tau_gap.value),
            "closed_loop_h2": number(k.closed_loop_h2),
            "closed_loop_hinf": number(k.closed_loop_hinf),
            "innovations_h2": number(k.innovations_h2),
            "innovations_hinf": number(k.innovations_hinf),
            "weighted_innovations_hinf": number(k.weighted_innovations_hinf),
            "c_admissible": number(k.c_admissible),
            "c_kf_ce": number(k.c_kf_ce),
            "c_kf_robust": number(k.c_kf_robust),
        },
        "c_id": {
            "past": id.past,
            "future": id.future,
            "future_noise_norm": number(id.future_noise_norm),
            "past_noise_min": number(id.past_noise_min),
            "hankel_sigma_n": number(id.hankel_sigma_n),
            "observability_sigma_n": number(id.observability_sigma_n),
            "value": number(id.value),
        },
        "regularization": {
            "evaluated_at": number(r.regularization),
            "admissible": number(k.c_admissible),
            "spec": number(r.spec_regularization),
            "spec_admissible": r.spec_regularization >= k.c_admissible,
        },
        "rows": rows,
    })
}

fn yes(b: bool) -> &'static str {
    if b {
        "yes"
    } else {
        "no"
    }
}

fn table(r: &Report) -> String {
    let k = &r.constants;
    let id = &r.c_id;
    let mut s = String::new();
    // Writing to a String cannot fail.
    let (rho_a, rho_cl) = (k.rho_a, k.rho_closed_loop);
    let _ = writeln!(s, "{}: n = {}, m = {}, rho(A) = {rho_a:.4}, rho(A - KC) = {rho_cl:.4}", r.spec, r.n, r.m);
    let _ = writeln!(s, "  ||K|| = {:.4}   ||C|| = {:.4}   ||R^1/2|| = {:.4}", k.norm_k, k.norm_c, k.norm_r_sqrt);
    let _ = writeln!(
        s,
        "  inf_rho tau(A-KC, rho) / (1 - rho) = {:.4} at rho = {:.4} (tau = {:.4}, attained at t = {})",
        k.tau_gap.value, k.tau_gap.rho, k.tau_gap.tau, k.tau_gap.peak
    );
    let _ = writeln!(s, "  ||R_(A-KC)||_H2 = {:.4}   ||R_(A-KC)||_Hinf = {:.4}", k.closed_loop_h2, k.closed_loop_hinf);
    let _ = writeln!(
        s,
        "  ||[R_A K; I] R^1/2||_H2 = {:.4}   ||[R_A K; I]||_Hinf = {:.4}   ||[R_A K; I] R^1/2||_Hinf = {:.4}",
        k.innovations_h2, k.innovations_hinf, k.weighted_innovations_hinf
    );
    let _ = writeln!(s, "  C_KF (Theorem 10): CE {:.4e}, robust {:.4e}", k.c_kf_ce, k.c_kf_robust);
    let _ = writeln!(
        s,
        "  C_ID (31), p = {}, f = {}: {:.4e}  (||Sigma_E,f|| = {:.4e}, sigma_min(Sigma_E,p) = {:.4e}, \
         sigma_n(G) = {:.4e}, sigma_n(O_(f-1) S) = {:.4e})",
        id.past,
        id.future,
        id.value,
        id.future_noise_norm,
        id.past_noise_min,
        id.hankel_sigma_n,
        id.observability_sigma_n
    );
    let spec_note = if r.spec_regularization >= k.c_admissible { "admissible" } else { "below it: not admissible" };
    let _ = writeln!(
        s,
        "  Theorem 3: smallest admissible C = 2 (1 + ||K||) ||R_(A-KC)||_H2 = {:.4}; the spec's C = {} is {spec_note}",
        k.c_admissible, r.spec_regularization
    );
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "Errors eps_A = eps_C = eps_K = eps_R = eps. Theorem 1 (CE) at rho = {:.4}; Theorem 3 (robust) at C = {:.4}.",
        k.tau_gap.rho, r.regularization
    );
    let _ = writeln!(s, "A bound is a guarantee on J_state only where its conditions hold.");
    let _ = writeln!(
        s,
        "{:>10}  {:>12} {:>8} {:>12}  {:>12} {:>9} {:>8} {:>12}",
        "eps", "T1 margin", "T1 holds", "T1 bound", "(8) margin", "(8) holds", "T3 holds", "T3 bound (9)"
    );
    for (eps, t1, t3) in &r.rows {
        let _ = writeln!(
            s,
            "{:>10.3e}  {:>12.4} {:>8} {:>12.4e}  {:>12.4} {:>9} {:>8} {:>12.4e}",
            eps,
            t1.margin,
            yes(t1.holds),
            t1.bound,
            t3.margin,
            yes(t3.condition8_holds),
            yes(t3.holds),
            t3.bound
        );
    }
    let _ = writeln!(s, "(margin: right side over left side of the condition; it holds when the margin is >= 1)");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        args: BoundsArgs,
    }

    fn paper_spec() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../examples/paper.toml")
    }

    #[test]
    fn eps_list_parses_with_commas_and_defaults() {
        let cli = Cli::parse_from(["bounds", "x.toml"]);
        assert_eq!(cli.args.eps, vec![0.001, 0.01, 0.1]);
        let cli = Cli::parse_from(["bounds", "x.toml", "--eps", "1e-4,0.5", "--past", "10", "--future", "8"]);
        assert_eq!(cli.args.eps, vec![1e-4, 0.5]);
        assert_eq!((cli.args.past, cli.args.future), (Some(10), Some(8)));
    }

    #[test]
    fn the_paper_system_report_has_the_admissible_c_and_a_row_per_eps() {
        let mut cli = Cli::parse_from(["bounds", "x.toml", "--eps", "0.001,0.01,0.1"]);
        cli.args.spec = paper_spec();
        let report = compute(&cli.args).unwrap();
        let doc = to_json(&report);
        let c = doc["constants"]["c_admissible"].as_f64().unwrap();
        assert!((c - 24.74).abs() < 5e-3, "{c}");
        assert_eq!(doc["regularization"]["spec_admissible"], Value::Bool(false));
        let rows = doc["rows"].as_array().unwrap();
        assert_eq!(rows.len(), 3);
        // The margins fall like 1 / eps.
        let margins: Vec<f64> = rows.iter().map(|r| r["theorem1"]["margin"].as_f64().unwrap()).collect();
        assert!(margins[0] > margins[1] && margins[1] > margins[2], "{margins:?}");
        let text = table(&report);
        assert!(text.contains("24.7371") && text.lines().count() > 12, "{text}");
    }

    #[test]
    fn bad_eps_is_an_input_error_naming_the_flag() {
        let mut cli = Cli::parse_from(["bounds", "x.toml", "--eps=-1"]);
        cli.args.spec = paper_spec();
        let e = compute(&cli.args).err().unwrap();
        assert!(matches!(&e, CliError::Input(m) if m.contains("--eps")), "{e}");
    }
}
