#!/usr/bin/env bash
# Set up, then run the whole test suite on a virtual X server (the GUI tests need one).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check core app tests benchmarks scripts
exec xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python -m pytest "$@"
