#!/usr/bin/env bash
# The whole test suite: formatting, lints, docs, unit and end-to-end tests, the default run's
# and the default fleet's quoted figures.
# Run from anywhere; installs nothing beyond the Rust components it checks for.
set -euo pipefail
cd "$(dirname "$0")/.."
# Each step's heading carries the UTC time it starts, so a log tells where the minutes go.
step() { echo "== $* ($(date -u +%H:%M:%S))"; }

have_component() { rustup component list --installed 2>/dev/null | grep -q "^$1"; }
for c in rustfmt clippy; do
  if ! have_component "$c"; then
    timeout 300 rustup component add "$c"
  fi
done

step "cargo fmt --check"
cargo fmt --all -- --check
step "cargo clippy --all-targets -D warnings"
cargo clippy --workspace --all-targets --locked -- -D warnings
step "cargo doc (warnings are errors)"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --locked --quiet
step "slk-core as no_std (host, then a Cortex-M4F target when rustup can add it)"
cargo clippy -p slk-core --no-default-features --locked -- -D warnings
cargo build -p slk-core --no-default-features --locked
if timeout 120 rustup target add thumbv7em-none-eabihf >/dev/null 2>&1; then
  cargo build -p slk-core --no-default-features --target thumbv7em-none-eabihf --locked
else
  echo "skip: rustup could not add thumbv7em-none-eabihf here; no embedded build"
fi
step "cargo test (the firmware test runs under qemu-system-arm when it is installed)"
cargo test --workspace --locked
step "Python package: wheel into a fresh virtual environment, pytest, mypy, stubtest"
venv="target/py-venv"
rm -rf "$venv"
python3 -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check "./crates/slk-py[test,ray]"
step "pytest"
# The binaries pytest compares with (the Rust reference values, a `--quick` run) are the ones
# `cargo test` built above; without these, pytest's `cargo run` would build them once more
# with other features.
built="$(cargo metadata --no-deps --format-version 1 --locked \
  | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')/debug"
if [ -x "$built/slk-train" ] && [ -x "$built/examples/parity" ]; then
  export SLK_TRAIN_BIN="$built/slk-train" SLK_PARITY_BIN="$built/examples/parity"
fi
# The Ray and Gymnasium tests must run here, not skip.
SLK_REQUIRE_OPTIONAL=1 "$venv/bin/python" -m pytest -q crates/slk-py/tests
step "the default run and the control figures the docs quote (docs/control-bar.json)"
if [ -x "$built/slk-train" ]; then
  rm -rf target/default-run
  "$built/slk-train" --out target/default-run >target/default-run.log 2>&1 \
    || { tail -20 target/default-run.log; exit 1; }
  python3 scripts/control_bar.py target/default-run
  step "the default fleet and the fleet figures the docs quote (docs/fleet-bar.json)"
  rm -rf target/fleet-default
  "$built/slk-train" fleet --out target/fleet-default >target/fleet-default.log 2>&1 \
    || { tail -20 target/fleet-default.log; exit 1; }
  python3 scripts/fleet_bar.py target/fleet-default
else
  echo "error: $built/slk-train was not built by cargo test" >&2
  exit 1
fi
step "mypy --strict, stubtest"
"$venv/bin/python" -m mypy --strict crates/slk-py/python/slk
"$venv/bin/python" -m mypy --strict crates/slk-py/tests/typed_usage.py
"$venv/bin/python" -m mypy.stubtest slk._slk
step "done"
