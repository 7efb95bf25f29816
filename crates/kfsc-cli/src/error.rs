//! The CLI's error: bad input (exit 2) or an algorithmic failure (exit 1), each with a
//! message that names the file, key or value.

use std::fmt;
use std::path::Path;

use plotters::drawing::DrawingAreaErrorKind;
use plotters_backend::DrawingErrorKind;

/// An error the CLI reports and exits with.
#[derive(Debug)]
pub enum CliError {
    /// The user's input is wrong: exit code 2.
    Input(String),
    /// Valid input on which an algorithm failed: exit code 1.
    Failure(String),
}

impl CliError {
    /// The process exit code.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Input(_) => 2,
            CliError::Failure(_) => 1,
        }
    }

    /// A core error, with what was being done (for example the file it came from).
    pub fn core(context: impl fmt::Display, e: kfsc_core::Error) -> Self {
        let msg = format!("{context}: {e}");
        if e.is_input_error() {
            CliError::Input(msg)
        } else {
            CliError::Failure(msg)
        }
    }

    /// Bad input with a message.
    pub fn input(msg: impl Into<String>) -> Self {
        CliError::Input(msg.into())
    }
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CliError::Input(m) | CliError::Failure(m) => f.write_str(m),
        }
    }
}

/// Result alias of the CLI.
pub type CliResult<T> = Result<T, CliError>;

/// A drawing error of the figure at `path`: a file that cannot be written (a missing folder,
/// a directory, no permission) is the user's input, exit 2; anything else is a failure of
/// the drawing, exit 1.
pub fn draw_error(path: &Path) -> impl Fn(DrawingAreaErrorKind<std::io::Error>) -> CliError + Copy + '_ {
    move |e| match e {
        DrawingAreaErrorKind::BackendError(DrawingErrorKind::DrawingError(io)) => {
            CliError::input(format!("{}: cannot write the figure: {io}", path.display()))
        }
        other => CliError::Failure(format!("{}: cannot draw: {other}", path.display())),
    }
}
