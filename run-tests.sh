#!/usr/bin/env bash
# Build everything from a fresh clone and run every test suite: the Rust core's tests, then the
# Python package (built by maturin into .venv) under pytest. Exits non-zero if any suite fails.
set -u
cd "$(dirname "$0")"

status=0
python=${PYTHON:-python3}

# The Rust suite, with the environment given (`VOXRAY_SIMD=0`: the portable path a CPU
# without AVX2 takes; the build is reused).
rust_suite() {
  echo "== Rust: cargo test (voxray-core${1:+, $1})"
  local log rc
  log=$(mktemp)
  env ${1:+"$1"} cargo test -p voxray-core --release >"$log" 2>&1
  rc=$?
  grep -E "^(test result|error|---- )" "$log"
  if [ $rc -ne 0 ]; then status=1; tail -60 "$log"; fi
  rm -f "$log"
}
rust_suite ""
rust_suite VOXRAY_SIMD=0

echo "== Browser: Debian's chromium for the viewer tests"
if [ ! -x /usr/bin/chromium ]; then
  apt=""
  if [ "$(id -u)" = 0 ]; then apt="apt-get"; elif command -v sudo >/dev/null 2>&1; then apt="sudo -n apt-get"; fi
  if [ -n "$apt" ]; then
    ($apt update -qq && DEBIAN_FRONTEND=noninteractive $apt install -y -qq chromium) >/dev/null 2>&1 \
      || echo "voxray: could not install chromium; the browser tests will say so"
  else
    echo "voxray: no root and no sudo: cannot install chromium; the browser tests will say so"
  fi
fi
[ -x /usr/bin/chromium ] && /usr/bin/chromium --version 2>/dev/null | head -1

echo "== Python: build and install into .venv"
if [ ! -x .venv/bin/python ]; then "$python" -m venv .venv || exit 1; fi
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
if ! .venv/bin/python -m pip install -q ".[test]"; then
  echo "voxray: building the Python package failed"; exit 1
fi

echo "== Python: pytest"
.venv/bin/python -m pytest -q -p no:cacheprovider tests
rc=$?
if [ $rc -ne 0 ]; then status=1; fi

exit $status
