#!/usr/bin/env bash
# Run the whole relloc test suite: set up if needed, lint (ruff), type-check
# (mypy), then every package's pytest tests. Exits non-zero on any failure and
# ends with pytest's summary line.
#
# Usage: scripts/test.sh [extra pytest arguments, e.g. -k geometry or a test path]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

"$ROOT/scripts/setup.sh"
# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"

PY_DIRS=(relloc_sensor_driver relloc_filters relloc_fuser relloc_sim scripts bench)
existing=()
for d in "${PY_DIRS[@]}"; do [ -d "$d" ] && existing+=("$d"); done

echo "[test] ruff check"
ruff check "${existing[@]}"
echo "[test] ruff format --check"
ruff format --check --quiet "${existing[@]}"
echo "[test] mypy"
mypy_targets=()
for d in relloc_sensor_driver relloc_filters relloc_fuser relloc_sim; do mypy_targets+=("$d/$d"); done
mypy "${mypy_targets[@]}"

echo "[test] pytest"
# Node processes log into temporary folders (relloc_sim.procs.ProcessGroup); give the
# run one private TMPDIR, removed when every test passed, kept (and named) otherwise.
run_tmp="$(mktemp -d "${TMPDIR:-/tmp}/relloc-test-XXXXXX")"
set +e
TMPDIR="$run_tmp" python -m pytest relloc_*/test "$@"
rc=$?
set -e
if [ "$rc" -eq 0 ]; then
  rm -rf "$run_tmp"
else
  echo "[test] process logs of this run kept in $run_tmp" >&2
fi
if [ "$rc" -eq 5 ]; then
  echo "[test] pytest collected no tests" >&2
fi
exit "$rc"
