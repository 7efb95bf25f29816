//! `kfsc simulate SPEC --samples T --seed S`: one CSV row per time step, m columns.

use kfsc_core::simulate::simulate;

use crate::args::SimulateArgs;
use crate::error::{CliError, CliResult};
use crate::files::{csv_text, read_system, write_output};

pub fn run(args: &SimulateArgs) -> CliResult<()> {
    if args.samples == 0 {
        return Err(CliError::input("--samples: must be at least 1"));
    }
    let (_, model, _) = read_system(&args.spec)?;
    let traj = simulate(&model, args.samples, args.seed, false).map_err(|e| CliError::core(args.spec.display(), e))?;
    write_output(args.output.as_ref(), &csv_text(traj.outputs.as_ref()))
}
