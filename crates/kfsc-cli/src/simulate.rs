//! `kfsc simulate SPEC --samples T --seed S [--inputs-out u.csv]`: one CSV row per time step,
//! m columns.
//!
//! The output's size is checked against the memory budget first; a system with
//! `rho(A) >= 1` is an error unless `--allow-unstable` (or `[system] allow_unstable = true`)
//! asks for it, and a trajectory that leaves the finite numbers stops with an error naming
//! the step and `rho(A)`. The CSV is streamed to the file or stdout.
//!
//! A `[system]` with `B` is driven by the `[input]` table: `white` and `prbs` inputs are drawn
//! from the seed's input stream ([`kfsc_core::simulate::input_seed`], distinct from the
//! noise's), a `file` input (its path relative to the spec's folder) supplies its first T
//! rows. `--inputs-out` writes the input used. The PRBS here starts a level at every multiple
//! of the period, as it always did; `kfsc run`'s trials draw the random-phase (stationary)
//! PRBS instead ([`kfsc_core::simulate::stationary_prbs_input`]).

use std::path::Path;

use faer::Mat;
use kfsc_core::budget::check_trajectory;
use kfsc_core::simulate::{input_seed, simulate, simulate_with_inputs};
use kfsc_core::spec::{InputSpec, Spec};

use crate::args::SimulateArgs;
use crate::error::{CliError, CliResult};
use crate::files::{read_csv, read_system, write_csv};

/// Reads the file of a `kind = "file"` `[input]` table and attaches its values to the spec
/// ([`InputSpec::attach_signal`], which also records the hash of its values); any other
/// table is left alone. A relative `path` is resolved against `base`, the spec file's folder
/// (as `[data] path` is). Every error names `input.path` and the file.
pub fn attach_input_file(spec: &mut Spec, base: &Path, origin: &str) -> CliResult<()> {
    let Some(table @ InputSpec::File { .. }) = spec.input.as_mut() else {
        return Ok(());
    };
    let InputSpec::File { path, signal: None, .. } = &*table else {
        return Ok(());
    };
    let resolved = base.join(path);
    let u = read_csv(&resolved).map_err(|e| {
        CliError::input(format!("{origin}: input.path = {path:?} (relative to the spec's folder): {e}"))
    })?;
    table.attach_signal(u).map_err(|e| CliError::core(origin, e))
}

/// The input of `samples` steps for a system with `inputs` input columns, as `[input]` says
/// (a file input attached first, [`attach_input_file`]); `origin` names the spec in errors.
pub fn input_for(spec: &Spec, inputs: usize, samples: usize, seed: u64, origin: &str) -> CliResult<Mat<f64>> {
    let table = spec.input.as_ref().ok_or_else(|| {
        CliError::input(format!(
            "{origin}: [system] has B ({inputs} inputs) but there is no [input] table; add one with kind = \"white\", \
             \"prbs\" or \"file\""
        ))
    })?;
    if let InputSpec::File { path, signal: Some(u), .. } = table {
        if u.ncols() != inputs || u.nrows() < samples {
            return Err(CliError::input(format!(
                "{origin}: [input] path = {path:?} is {} x {}, expected at least {samples} rows and {inputs} columns",
                u.nrows(),
                u.ncols()
            )));
        }
    }
    table.generate(samples, inputs, input_seed(seed)).map_err(|e| CliError::core(origin, e))
}

pub fn run(args: &SimulateArgs) -> CliResult<()> {
    if args.samples == 0 {
        return Err(CliError::input("--samples: must be at least 1"));
    }
    let origin = args.spec.display().to_string();
    let (mut spec, model, inn) = read_system(&args.spec)?;
    attach_input_file(&mut spec, args.spec.parent().unwrap_or(Path::new(".")), &origin)?;
    check_trajectory(args.samples, inn.m(), "--samples").map_err(|e| CliError::core(&origin, e))?;
    let allowed = args.allow_unstable || spec.system.as_ref().is_some_and(|s| s.allow_unstable);
    let rho = inn.rho_a().map_err(|e| CliError::core(&origin, e))?;
    if rho >= 1.0 && !allowed {
        return Err(CliError::input(format!(
            "{origin}: [system] A has rho(A) = {rho:.6} >= 1: its outputs grow without bound; pass --allow-unstable \
             (or set [system] allow_unstable = true) to simulate it anyway"
        )));
    }
    if model.inputs() == 0 {
        if spec.input.is_some() {
            return Err(CliError::input(format!("{origin}: an [input] table needs [system] B (n x m_u)")));
        }
        if args.inputs_out.is_some() {
            return Err(CliError::input(format!("--inputs-out: the system in {origin} has no input (no [system] B)")));
        }
        let traj = simulate(&model, args.samples, args.seed, false).map_err(|e| CliError::core(&origin, e))?;
        return write_csv(args.output.as_ref(), traj.outputs.as_ref());
    }
    let u = input_for(&spec, model.inputs(), args.samples, args.seed, &origin)?;
    let traj = simulate_with_inputs(&model, u.as_ref(), args.seed, false).map_err(|e| CliError::core(&origin, e))?;
    if let Some(path) = &args.inputs_out {
        write_csv(Some(path), u.as_ref())?;
    }
    write_csv(args.output.as_ref(), traj.outputs.as_ref())
}
