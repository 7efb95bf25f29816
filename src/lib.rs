//! Holder crate for the workspace-level tests and benches; it has no API of its own.
