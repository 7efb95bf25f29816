//! The CLI's error: bad input (exit 2) or an algorithmic failure (exit 1), each with a
//! message that names the file, key or value.

use std::fmt;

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
