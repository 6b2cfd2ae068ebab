"""Track a whole trial: the Python API behind ``handtrack track`` and the app."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from handtrack.geometry.handedness import CalibrationError, check_handedness
from handtrack.geometry.rootframe import root_frames
from handtrack.io.markerdata import MarkerData, TrialFormatError
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import DIGITS, FINGERS, PROTOCOL_MARKER_SET
from handtrack.model.params import HandModel
from handtrack.tracking.options import TrackerOptions
from handtrack.tracking.quality import trial_quality
from handtrack.tracking.smoother import smooth_trial
from handtrack.tracking.tracker import Tracker
from handtrack.tracking.uncertainty import calibrated_sd, sd_scale

CHUNK = 256  # frames per call of the compiled loop: cancel and row-writing granularity


@dataclass(frozen=True)
class TrackingResult:
    """Per-frame states (T, 29; mm and rad; NaN before initialisation) and bookkeeping."""

    states: np.ndarray
    rate_hz: float
    n_missing: np.ndarray  # (T,) markers missing per frame
    rejected: np.ndarray  # (T,) samples rejected by the innovation gate per frame
    init_frame: int
    reinitialisations: int
    step_us: np.ndarray  # (T,) time per frame of the forward pass
    smoothed: bool
    first_frame: int = 0
    fit_rms_mm: np.ndarray | None = None  # (T,) RMS distance of the seen markers from the model (NaN: none seen)
    flags: tuple[str, ...] = ()  # (T,) "reinit:T;misfit:M;gated:I_TIP" (interfaces.md)
    sd: np.ndarray | None = None  # (T, 29) SD of every state (mm, rad): the filter's, or the smoother's

    @property
    def median_us(self) -> float:
        valid = self.step_us[self.init_frame + 1 :] if self.init_frame >= 0 else self.step_us
        return float(np.median(valid)) if len(valid) else float("nan")

    def positions(self, model: HandModel) -> np.ndarray:
        """(T, 21, 3) points of the positions CSV (NaN where not tracked); (T, 23, 3) with the palm arch's."""
        ok = np.isfinite(self.states).all(axis=1)
        kin = HandKinematics(model)
        out = np.full((len(self.states), len(kin.point_names) - kin.n_markers, 3), np.nan)
        if ok.any():
            out[ok] = kin.points_many(self.states[ok])[:, kin.n_markers :]
        return out

    def summary(self) -> str:
        tracked = int(np.isfinite(self.states).all(axis=1).sum())
        return summary_line(
            len(self.states),
            tracked,
            int(self.rejected.sum()),
            self.median_us,
            self.init_frame,
            self.reinitialisations,
            self.smoothed,
        )


def summary_line(
    frames: int,
    tracked: int,
    rejected: int,
    median_us: float,
    init_frame: int,
    reinitialisations: int,
    smoothed: bool = False,
) -> str:
    """The one-line summary `handtrack track` prints."""
    parts = [
        f"frames {frames}",
        f"tracked {tracked}",
        f"rejected samples {rejected}",
        f"median {median_us:.1f} us per frame",
    ]
    if init_frame > 0:
        parts.append(f"started at frame {init_frame} (earlier frames lack the markers to initialise)")
    if reinitialisations:
        parts.append(f"{reinitialisations} re-initialisations after long occlusions")
    if smoothed:
        parts.append("smoothed (RTS)")
    return ", ".join(parts)


def check_model_fits_trial(model: HandModel, data: MarkerData) -> None:
    """The trial must hold the model's markers, and its hand match the model's (flexion goes palmar)."""
    ms = model.marker_set
    if data.labels != ms.labels:
        what = "the 24 protocol markers" if ms == PROTOCOL_MARKER_SET else "the markers the model was calibrated on"
        raise TrialFormatError(
            f"{data.source}: trial must hold {what} ({', '.join(ms.root + ms.palm)} besides the digit markers); "
            "map its labels with the label map used in calibration"
        )
    centre = np.asarray(model.bracelet_centre_mm)
    bf = root_frames(data.points[:, : len(ms.root)], model.root_template_mm() - centre, model.hand)
    if not bf.valid.any():
        return  # no root frame anywhere: the tracker reports that the trial cannot start
    can = bf.to_canonical(data.points)
    try:
        start = ms.digit_slice.start
        ends = [(ms.digit_rows(d)[0] - start, ms.digit_rows(d)[-1] - start) for d in FINGERS]
        check_handedness(can[:, ms.digit_slice], model.hand, ends)
    except CalibrationError as exc:
        raise CalibrationError(f"{data.source}: {exc} (is this model for another hand?)") from None


def track(
    model: HandModel,
    data: MarkerData,
    options: TrackerOptions | None = None,
    smooth: bool = False,
    on_frame: Callable[[int, np.ndarray | None], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> TrackingResult:
    """Track ``data`` (label-mapped to the protocol) with ``model``.

    ``on_frame(t, state)`` is called for every frame (state None before initialisation), e.g. to
    write rows as they come, after each stretch of ``CHUNK`` frames; ``should_stop()`` is polled
    before each stretch to cancel. ``step_us`` is each stretch's time per frame.
    """
    check_model_fits_trial(model, data)
    tracker = Tracker(model, data.rate_hz, options)
    n, pts = data.n_frames, data.points
    log = tracker.log(n, history=smooth)  # smoothing's first pass is this one
    step_us = np.zeros(n)
    for start in range(0, n, CHUNK):
        if should_stop is not None and should_stop():
            raise InterruptedError(f"tracking cancelled at frame {start}")
        stop = min(start + CHUNK, n)
        t0 = time.perf_counter()
        tracker.run(pts, log, start, stop)
        step_us[start:stop] = (time.perf_counter() - t0) * 1e6 / (stop - start)
        if on_frame is not None and not smooth:
            for t in range(start, stop):
                on_frame(t, log.states[t] if t >= tracker.init_frame >= 0 else None)
    if tracker.init_frame < 0:
        raise TrialFormatError(
            f"{data.source}: no frame has the markers needed to start tracking "
            "(3 root markers and 3 of every digit's 4)"
        )
    states, sd = log.states, log.sd
    if smooth:
        states, sd, _ = smooth_trial(lambda: Tracker(model, data.rate_hz, options), pts, forward=(tracker, log))
        if tracker.options.sd_calibration:
            ms = model.marker_set
            hidden = np.stack(
                [(~np.isfinite(pts[:, ms.digit_rows(d)]).all(axis=2)).sum(axis=1) for d in DIGITS], axis=1
            )
            which = {"scheme": tracker.options.scheme, "process": tracker.options.process}
            scale = sd_scale(model, data.rate_hz, smoothed=True, **which)
            sd = calibrated_sd(sd, smoothed=True, hidden=hidden, noise=scale, **which)
        if on_frame is not None:
            for t in range(n):
                on_frame(t, states[t] if np.isfinite(states[t]).all() else None)
    events = [tracker.frame_events.get(t, []) for t in range(n)]
    n_missing = (~np.isfinite(pts).all(axis=2)).sum(axis=1)
    fit, flags = trial_quality(model, states, pts, log.gated, events)
    return TrackingResult(
        states,
        data.rate_hz,
        n_missing,
        log.rejected,
        tracker.init_frame,
        tracker.reinit_count,
        step_us,
        smooth,
        data.first_frame,
        fit,
        flags,
        sd,
    )
