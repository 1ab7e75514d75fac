#!/usr/bin/env bash
# The whole test suite: the Rust workspace's tests, then the Python package's (built into a venv
# of its own under target/, from PyPI's numpy, pytest and Ray) against the command just built.
set -euo pipefail
cd "$(dirname "$0")"
cargo test --release --workspace
venv="${EPIFLOW_VENV:-target/python-venv}"
if [ ! -x "$venv/bin/python" ]; then
  python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install -q --disable-pip-version-check "./python[test]"
EPIFLOW_BIN="$PWD/target/release/epiflow" "$venv/bin/python" -m pytest -q python/tests
