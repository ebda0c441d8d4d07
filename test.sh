#!/usr/bin/env bash
# Runs flowpilot's test suite; creates .venv and installs everything on first use.
#   ./test.sh                    everything: the suite on two workers (see tests/conftest.py), then
#                                the SITL flights (marker sitl) alone, one after another
#   ./test.sh [pytest arguments] one pytest run with those arguments, on two workers
set -euo pipefail
cd "$(dirname "$0")"
. ./scripts/env.sh
if [ "$#" -gt 0 ]; then
  exec python -m pytest -q -n 2 --dist loadgroup "$@"
fi
# The SITL flights assert that the companion answers every sample within a control period of
# vehicle time; beside the offline tests' compiling and number crunching on a two-core machine it
# fell behind (p99 11-17 ms of wall time), so they run after the rest, with nothing beside them.
status=0
python -m pytest -q -n 2 --dist loadgroup -m "not sitl" || status=$?
python -m pytest -q -n 0 -m sitl || status=$((status ? status : $?))
exit "$status"
