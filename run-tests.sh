#!/usr/bin/env bash
# Build everything from a fresh clone and run every test suite: formatting and lints, the Rust
# core's tests (the portable path is tested in the same process, by option), a build of the core
# with its vector kernels compiled out (what a non-x86_64 target gets), then the Python package
# (built by maturin into .venv) under pytest. Prints what each stage does and how long it took;
# exits non-zero if any stage fails.
set -u
cd "$(dirname "$0")"

status=0
python=${PYTHON:-python3}
started=$(date +%s)

# stage NAME COMMAND...: run a stage, print its time, remember a failure.
stage() {
  local name=$1 t0 rc
  shift
  echo "== $name"
  t0=$(date +%s)
  "$@"
  rc=$?
  if [ "$rc" -ne 0 ]; then status=1; fi
  echo "   ($name: $(( $(date +%s) - t0 )) s$([ "$rc" -ne 0 ] && echo ", FAILED with exit $rc"))"
  return 0
}

# Quiet commands: their output only when they fail (cargo's summary lines always).
quiet() {
  local log rc
  log=$(mktemp)
  "$@" >"$log" 2>&1
  rc=$?
  grep -E "^(test result|error|---- |warning: unused)" "$log"
  if [ $rc -ne 0 ]; then tail -60 "$log"; fi
  rm -f "$log"
  return $rc
}

stage "Rust: cargo fmt --check" cargo fmt --all -- --check
stage "Rust: cargo clippy -D warnings (every target)" \
  quiet cargo clippy --workspace --all-targets --release -- -D warnings
stage "Rust: the core without its vector kernels (clippy --no-default-features)" \
  quiet cargo clippy -p voxray-core --no-default-features --release -- -D warnings
stage "Rust: cargo test (voxray-core)" quiet cargo test -p voxray-core --release

install_chromium() {
  if [ ! -x /usr/bin/chromium ]; then
    local apt=""
    if [ "$(id -u)" = 0 ]; then apt="apt-get"; elif command -v sudo >/dev/null 2>&1; then apt="sudo -n apt-get"; fi
    if [ -n "$apt" ]; then
      ($apt update -qq && DEBIAN_FRONTEND=noninteractive $apt install -y -qq chromium) >/dev/null 2>&1 \
        || echo "voxray: could not install chromium; the browser tests will say so"
    else
      echo "voxray: no root and no sudo: cannot install chromium; the browser tests will say so"
    fi
  fi
  [ -x /usr/bin/chromium ] && /usr/bin/chromium --version 2>/dev/null | head -1
  return 0
}
stage "Browser: Debian's chromium for the viewer tests" install_chromium

build_python() {
  if [ ! -x .venv/bin/python ]; then "$python" -m venv .venv || return 1; fi
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
  if ! .venv/bin/python -m pip install -q ".[test]"; then
    echo "voxray: building the Python package failed"; return 1
  fi
}
stage "Python: build and install into .venv (maturin, release)" build_python
if [ $status -ne 0 ] && [ ! -x .venv/bin/python ]; then exit 1; fi

stage "Python: pytest" .venv/bin/python -m pytest -q -p no:cacheprovider tests

echo "== all stages: $(( $(date +%s) - started )) s, $([ $status -eq 0 ] && echo passed || echo FAILED)"
exit $status
