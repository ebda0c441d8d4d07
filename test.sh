#!/usr/bin/env bash
# Runs flowpilot's test suite; creates .venv and installs everything on first use.
#   ./test.sh [pytest arguments]   (two workers: see tests/conftest.py)
set -euo pipefail
cd "$(dirname "$0")"
. ./scripts/env.sh
exec python -m pytest -q -n 2 --dist loadgroup "$@"
