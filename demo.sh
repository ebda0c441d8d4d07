#!/usr/bin/env bash
# Flies the paper's Sec. 6.2 mission (three obstacles) and shows the result; creates .venv and
# installs everything on first use.  Outputs go to out/demo/.
#   ./demo.sh [mission.yaml]
set -euo pipefail
cd "$(dirname "$0")"
. ./scripts/env.sh
mission="${1:-missions/paper_obstacles.yaml}"
mkdir -p out/demo
companion simulate "$mission" --report out/demo/report.json --plot out/demo --log out/demo/log.csv
