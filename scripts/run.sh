#!/usr/bin/env bash
# Set up, then open the app on the bundled sample session.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
if [ -z "${DISPLAY:-}" ] && [ -z "${WAYLAND_DISPLAY:-}" ]; then
  echo "run: no display found; starting the app on a virtual X server (xvfb-run)" >&2
  exec xvfb-run -a -s "-screen 0 1600x1000x24" .venv/bin/handtrack-gui sample_data "$@"
fi
exec .venv/bin/handtrack-gui sample_data "$@"
