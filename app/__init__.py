"""HandTrack's desktop app (PySide6); the numerical work lives in ``core``."""

import os

# Without a GPU, VTK draws through Mesa's llvmpipe, which by default rasterises on every core. One
# thread draws the small 3-D hand fast enough and leaves a core to the live tracker and the capture
# stream (measured: live latency p99 5.2 -> 4.0 ms at 480 Hz on 2 cores; benchmarks/bench_live.py).
# A user's own setting wins; with a GPU driver the variable is ignored.
os.environ.setdefault("LP_NUM_THREADS", "1")
