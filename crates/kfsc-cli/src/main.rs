//! `kfsc`: learn a Kalman filter for an unknown linear system from data.
//!
//! A thin `main`: parse the arguments, run the verb, and render any error in one place
//! (exit 2 for bad input, 1 for an algorithmic failure).

// The doc comments of the argument structs are clap's `--help` text, where `[system]`
// names a spec table, not an intra-doc link (escaping it would print the backslashes),
// and `<spec name>` is a placeholder, not an HTML tag.
#![allow(rustdoc::broken_intra_doc_links, rustdoc::invalid_html_tags)]

mod args;
mod bounds;
mod data_run;
mod design;
mod error;
mod evaluate;
mod files;
mod filter;
mod forecast;
mod identify;
mod inspect;
mod merge;
mod order;
mod outdir;
mod plot;
mod plot_validate;
mod run;
mod simulate;
mod summary;
mod validate;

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
        Command::Validate(a) => validate::run(&a),
        Command::Forecast(a) => forecast::run(&a),
        Command::Order(a) => order::run(&a),
    }
}

/// A closed stdout (`kfsc run ... | head -1`) ends the process quietly with status 0, as
/// `rg` does: `println!` reports it by panicking, which this hook turns into that exit.
/// (The data verbs write through [`files::write_output`], which handles it without a panic.)
fn quiet_broken_pipe() {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let text = info
            .payload()
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| info.payload().downcast_ref::<&str>().copied())
            .unwrap_or("");
        if text.contains("failed printing to stdout") && text.contains("Broken pipe") {
            std::process::exit(0);
        }
        default(info);
    }));
}

fn main() -> ExitCode {
    quiet_broken_pipe();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("kfsc: error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
