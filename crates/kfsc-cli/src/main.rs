//! `kfsc`: learn a Kalman filter for an unknown linear system from data.
//!
//! A thin `main`: parse the arguments, run the verb, and render any error in one place
//! (exit 2 for bad input, 1 for an algorithmic failure).

mod args;
mod bounds;
mod data_run;
mod design;
mod error;
mod evaluate;
mod files;
mod filter;
mod identify;
mod inspect;
mod merge;
mod plot;
mod run;
mod simulate;
mod summary;

use std::process::ExitCode;

use clap::Parser;

use crate::args::{Cli, Command};
use crate::error::CliResult;

fn run(cli: Cli) -> CliResult<()> {
    match cli.command {
        Command::Inspect(a) => inspect::run(&a),
        Command::Simulate(a) => simulate::run(&a),
        Command::Identify(a) => identify::run(&a),
        Command::Design(a) => design::run(&a),
        Command::Evaluate(a) => evaluate::run(&a),
        Command::Filter(a) => filter::run(&a),
        Command::Bounds(a) => bounds::run(&a),
        Command::Run(a) => run::run(&a),
        Command::Check(a) => run::check(&a),
        Command::Plot(a) => plot::redraw(&a),
        Command::Merge(a) => merge::run(&a),
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("kfsc: error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
