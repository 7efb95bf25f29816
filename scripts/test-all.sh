#!/usr/bin/env bash
# Runs every test of the project from a fresh checkout: toolchain checks, formatting,
# lints and the API docs, the Rust tests (release profile, shared with `cargo run --release` and the
# benches), the benches' compilation, then the Python extension in its own virtual
# environment and its pytest suite.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/target}"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"

step() { printf '\n== %s\n' "$*"; }

step "toolchain"
command -v cargo >/dev/null || { echo "cargo not found: install Rust with rustup (https://rustup.rs)"; exit 1; }
command -v python3 >/dev/null || { echo "python3 not found: install Python 3.9 or newer"; exit 1; }
cargo --version
rustc --version
python3 --version
python3 -c 'import sys; sys.exit(0 if sys.version_info >= (3, 9) else "Python >= 3.9 is needed")'

step "format and lints"
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --release -- -D warnings
# The API docs build without warnings (broken or private intra-doc links among them).
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --quiet

step "Rust tests"
cargo test --workspace --release

if [ -d benches ] && ls benches/*.rs >/dev/null 2>&1; then
  step "benches compile"
  cargo bench --workspace --no-run
fi

if [ -f crates/kfsc-py/pyproject.toml ]; then
  step "Python extension"
  venv="$root/.venv"
  [ -x "$venv/bin/python" ] || python3 -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --upgrade pip
  "$venv/bin/python" -m pip install --quiet -r crates/kfsc-py/requirements-test.txt
  # maturin builds the native module kfsc._kfsc in the shared target dir (release profile)
  # and installs the package into the venv, editable.
  # A per-version module left by an older (non-abi3) build would shadow the abi3 one.
  rm -f crates/kfsc-py/python/kfsc/_kfsc.cpython-*.so
  (cd crates/kfsc-py && VIRTUAL_ENV="$venv" "$venv/bin/maturin" develop --release --quiet)
  step "pytest"
  # Includes mypy's stubtest of the hand-written stubs against the built module.
  "$venv/bin/python" -m pytest -q crates/kfsc-py/tests
fi
step "all tests passed"
