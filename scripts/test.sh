#!/usr/bin/env bash
# Set up, then run the whole test suite on a virtual X server (the GUI tests need one).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check core app tests benchmarks scripts
# Two test processes (pytest-xdist) share the virtual display; each test file stays on one of them, so a
# file's shared fixtures (a fork server, a simulated session) are made once. HT_TEST_WORKERS=0 runs in one
# process; more workers help only on a machine with more cores.
# One BLAS thread per test process: two workers each running OpenBLAS's two threads on two cores spend the
# time contending (the calibration and real-data tests took 175 s with that, 71 s without).
if [ "${HT_TEST_WORKERS:-2}" != 0 ]; then export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"; fi
exec xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/python -m pytest -n "${HT_TEST_WORKERS:-2}" --dist loadfile "$@"
