//! `kfsc simulate SPEC --samples T --seed S`: one CSV row per time step, m columns.
//!
//! The output's size is checked against the memory budget first; a system with
//! `rho(A) >= 1` is an error unless `--allow-unstable` (or `[system] allow_unstable = true`)
//! asks for it, and a trajectory that leaves the finite numbers stops with an error naming
//! the step and `rho(A)`. The CSV is streamed to the file or stdout.

use kfsc_core::budget::check_trajectory;
use kfsc_core::simulate::simulate;

use crate::args::SimulateArgs;
use crate::error::{CliError, CliResult};
use crate::files::{read_system, write_csv};

pub fn run(args: &SimulateArgs) -> CliResult<()> {
    if args.samples == 0 {
        return Err(CliError::input("--samples: must be at least 1"));
    }
    let origin = args.spec.display().to_string();
    let (spec, model, inn) = read_system(&args.spec)?;
    check_trajectory(args.samples, inn.m(), "--samples").map_err(|e| CliError::core(&origin, e))?;
    let allowed = args.allow_unstable || spec.system.as_ref().is_some_and(|s| s.allow_unstable);
    let rho = inn.rho_a().map_err(|e| CliError::core(&origin, e))?;
    if rho >= 1.0 && !allowed {
        return Err(CliError::input(format!(
            "{origin}: [system] A has rho(A) = {rho:.6} >= 1: its outputs grow without bound; pass --allow-unstable \
             (or set [system] allow_unstable = true) to simulate it anyway"
        )));
    }
    let traj = simulate(&model, args.samples, args.seed, false).map_err(|e| CliError::core(&origin, e))?;
    write_csv(args.output.as_ref(), traj.outputs.as_ref())
}
