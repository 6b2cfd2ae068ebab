"""What the palm arch's extra state costs per frame: the same subject tracked with and without it.

Run: .venv/bin/python benchmarks/bench_arch.py
Population subject 0 (right hand) is simulated twice, with a rigid palm and with a palm that arches (otherwise the
same hand); each is calibrated from its own trial (the first keeps its palm rigid, the second fits the arch) and
tracks its own pinch trial, in interleaved pairs (rigid, arched; 7 times), so a drift of the shared host's speed
hits both. (Dropping the arch from the arched model instead would time a model that misfits the ring and little
fingers: gating and re-solving, not the state.) Printed: each model's forward pass per frame
(``TrackingResult.median_us``: median over the pass's 256-frame stretches), median of the 7, and the median
and range of the per-pair ratio. Not a test: machines are shared and noisy.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from handtrack.calibration.calibrate import calibrate  # noqa: E402
from handtrack.calibration.subject import Subject  # noqa: E402
from handtrack.io import read_trial  # noqa: E402
from handtrack.simulate.population import OFFSET_MM  # noqa: E402
from handtrack.simulate.session import simulate_session  # noqa: E402
from handtrack.tracking.api import track  # noqa: E402

PAIRS = 7


def main() -> None:
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, arch in (("rigid", False), ("arch", True)):
            out = Path(tmp) / name
            simulate_session(out, 0, offset_mm=OFFSET_MM, population=True, arch=arch)
            model = calibrate(Subject.load(out / "subject.json"), [read_trial(out / "calibration.c3d").select()]).model
            if (model.arch is not None) != arch:
                raise SystemExit(
                    f"calibration {'kept' if arch else 'gave'} the {name} palm {'rigid' if arch else 'an arch'}"
                )
            runs[name] = (model, read_trial(out / "pinch.c3d").select())
        for model, data in runs.values():
            track(model, data)  # compile and warm both
        us = {"rigid": [], "arch": []}
        for _ in range(PAIRS):
            for name, (model, data) in runs.items():
                us[name].append(track(model, data).median_us)
    ratios = [a / r for a, r in zip(us["arch"], us["rigid"])]
    for name, v in us.items():
        print(f"default (full filter), palm {name:5s}: {statistics.median(v):6.1f} us per frame (median of {PAIRS})")
    print(f"arch / rigid per pair: median {statistics.median(ratios):.3f}, range {min(ratios):.3f}-{max(ratios):.3f}")


if __name__ == "__main__":
    main()
