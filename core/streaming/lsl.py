"""The only module that speaks pylsl: discovery, inlets and outlets with their XML descriptions."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

os.environ.setdefault("LSLAPICFG", str(Path(__file__).with_name("lsl_api.cfg")))  # read at liblsl's first use
import pylsl  # noqa: E402
import pylsl.util  # noqa: E402

from handtrack.io.markerdata import TrialFormatError
from handtrack.streaming.channels import ChannelDesc, MarkerLayout, parse_layout

MOCAP_TYPES = ("mocap",)  # compared lower-case: "MoCap" (XDF) and "Mocap" are both seen
ANGLES_TYPE = "JointAngles"
LostError = pylsl.util.LostError
local_clock = pylsl.local_clock


@dataclass(frozen=True)
class StreamSummary:
    """One stream seen on the network (from discovery; the description needs an inlet)."""

    name: str
    type: str
    channels: int
    rate_hz: float
    source_id: str
    hostname: str
    uid: str
    info: pylsl.StreamInfo | None = field(default=None, compare=False, repr=False)

    def text(self) -> str:
        return f"{self.name} ({self.type}, {self.channels} channels, {self.rate_hz:g} Hz, {self.hostname})"


def _summary(info: pylsl.StreamInfo) -> StreamSummary:
    return StreamSummary(
        info.name(),
        info.type(),
        info.channel_count(),
        info.nominal_srate(),
        info.source_id(),
        info.hostname(),
        info.uid(),
        info,
    )


def is_marker_candidate(s: StreamSummary) -> bool:
    """Type MoCap/Mocap, or any other float stream with three channels per marker (not our own outputs)."""
    if s.type.lower() in MOCAP_TYPES:
        return True
    return s.type != ANGLES_TYPE and s.channels > 0 and s.channels % 3 == 0


def find_marker_streams(wait_s: float = 1.0, name: str | None = None) -> list[StreamSummary]:
    """Marker-stream candidates on the network, MoCap-typed ones first, then by name."""
    infos = pylsl.resolve_byprop("name", name, 1, wait_s) if name else pylsl.resolve_streams(wait_s)
    found = [_summary(i) for i in infos]
    cands = [s for s in found if is_marker_candidate(s)]
    return sorted(cands, key=lambda s: (s.type.lower() not in MOCAP_TYPES, s.name))


def _resolve_info(summary: StreamSummary, wait_s: float) -> pylsl.StreamInfo | None:
    if summary.info is not None:
        return summary.info
    for info in pylsl.resolve_byprop("name", summary.name, 1, wait_s):
        if info.source_id() == summary.source_id and info.channel_count() == summary.channels:
            return info
    return None


def _channels(info: pylsl.StreamInfo) -> list[ChannelDesc]:
    out = []
    ch = info.desc().child("channels").child("channel")
    while not ch.empty():
        out.append(
            ChannelDesc(
                ch.child_value("label"), ch.child_value("marker"), ch.child_value("type"), ch.child_value("unit")
            )
        )
        ch = ch.next_sibling("channel")
    return out


class MarkerInlet:
    """An inlet on a marker stream, its marker layout, and clock-corrected chunk reads.

    Constructing it reads the description; :meth:`open` starts the data, so that consumers can be
    set up in between without a backlog building up.
    """

    def __init__(self, summary: StreamSummary, wait_s: float = 2.0) -> None:
        info = _resolve_info(summary, wait_s)
        if info is None:
            raise TrialFormatError(f"LSL stream {summary.name!r} not found")
        self.summary = summary
        self._inlet = pylsl.StreamInlet(info, max_buflen=360, recover=False, processing_flags=pylsl.proc_clocksync)
        full = self._inlet.info(timeout=wait_s)
        self.layout: MarkerLayout = parse_layout(_channels(full), full.channel_count(), f"LSL stream {summary.name!r}")
        self._wait_s = wait_s
        # the first clock-offset estimate takes a few probes; get it now, not while samples queue up
        self.clock_offset_s = self._inlet.time_correction(timeout=wait_s)

    def open(self) -> None:
        """Start the data connection (the description alone does not make us a consumer)."""
        self._inlet.open_stream(timeout=self._wait_s)

    def pull(self, timeout_s: float, max_samples: int = 4096) -> tuple[np.ndarray, np.ndarray]:
        """(timestamps (k,) in local clock, points (k, markers, 3) mm); k may be 0. Raises LostError."""
        samples, ts = self._inlet.pull_chunk(
            timeout=timeout_s, max_samples=max_samples, min_samples=1, as_numpy=True
        )  # min_samples=1: return as soon as a sample is there (low latency)
        if samples is None or len(ts) == 0:
            return np.empty(0), np.empty((0, len(self.layout.labels), 3))
        return np.asarray(ts, dtype=float), self.layout.to_points(samples)

    def close(self) -> None:
        self._inlet.close_stream()


def open_values_inlet(name: str, stream_type: str, wait_s: float) -> tuple[pylsl.StreamInlet, int, float]:
    """(open inlet, channel count, nominal rate) of the stream ``name`` of type ``stream_type``."""
    for info in pylsl.resolve_byprop("name", name, 1, wait_s):
        if info.type() == stream_type:
            inlet = pylsl.StreamInlet(info, max_buflen=60, recover=False, processing_flags=pylsl.proc_clocksync)
            inlet.open_stream(timeout=wait_s)
            return inlet, info.channel_count(), info.nominal_srate()
    raise TrialFormatError(f"no LSL stream {name!r} of type {stream_type} found within {wait_s:g} s")


def marker_outlet(
    name: str, labels: tuple[str, ...], rate_hz: float, source_id: str | None = None
) -> pylsl.StreamOutlet:
    """A MoCap outlet (float32, mm) whose description names every channel the XDF way."""
    info = pylsl.StreamInfo(name, "MoCap", 3 * len(labels), rate_hz, pylsl.cf_float32, source_id or name)
    chans = info.desc().append_child("channels")
    for lab in labels:
        for axis in "XYZ":
            c = chans.append_child("channel")
            c.append_child_value("label", f"{lab}_{axis}")
            c.append_child_value("marker", lab)
            c.append_child_value("type", f"Position{axis}")
            c.append_child_value("unit", "millimeters")
    info.desc().append_child("acquisition").append_child_value("manufacturer", "HandTrack replay")
    return pylsl.StreamOutlet(info, chunk_size=1, max_buffered=360)


def angles_outlet(name: str, columns: tuple[str, ...], rate_hz: float) -> pylsl.StreamOutlet:
    """The tracker's JointAngles outlet: one float channel per joint-angle CSV column after ``time_s``."""
    info = pylsl.StreamInfo(name, ANGLES_TYPE, len(columns), rate_hz, pylsl.cf_float32, name)
    chans = info.desc().append_child("channels")
    for col in columns:
        c = chans.append_child("channel")
        c.append_child_value("label", col)
        unit = "millimeters" if col.endswith("_mm") else "degrees" if col.endswith("_deg") else "count"
        c.append_child_value("unit", unit)
    return pylsl.StreamOutlet(info, chunk_size=1, max_buffered=60)
