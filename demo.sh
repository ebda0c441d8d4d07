#!/usr/bin/env bash
# Starts the built-in simulator, flies the paper's Sec. 6.2 mission (three obstacles) against it
# over UDP and shows the result; creates .venv and installs everything on first use.
# Outputs (report, figures, tlog and CSV logs) go to out/demo/.
#   ./demo.sh [mission.yaml] [--speed N]
set -euo pipefail
cd "$(dirname "$0")"
. ./scripts/env.sh
exec companion demo "$@"
