"""Thicknesses that were not measured: the nominal hand's, scaled by this subject's finger length.

Finger length is read off the calibration trial(s): the spacing of each finger's four markers when
the finger is straight, divided by the nominal finger's link-length sum; the median over the four
fingers is the scale. Estimates are flagged
(``thickness_estimated`` in the subject, a warning in the quality report, ``meta`` of the model):
joint centres then depend on an average hand's proportions, not on this subject's calipers.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from handtrack.calibration.subject import THICKNESS_RANGE_MM, Subject, SubjectError
from handtrack.io.markerdata import MarkerData
from handtrack.model.layout import FINGERS, THICKNESS_LABELS
from handtrack.model.nominal import NOMINAL_FINGER_LENGTHS_MM, NOMINAL_THICKNESS_MM

ESTIMATED_KEY = "thickness_estimated"


def hand_scale(trials: list[MarkerData]) -> float:
    """This hand's size relative to the nominal one, from the finger markers' spacing.

    Dorsal markers spread apart as a joint flexes (they sit outside the joint's axis, and the skin
    stretches), so each of a finger's three marker-to-marker distances is taken at its low end (5th
    percentile over frames): the finger straight, where the spacing is the link length.
    """
    ratios = []
    for d in FINGERS:
        cols = [{lab: i for i, lab in enumerate(tr.labels)} for tr in trials]
        total, ok = 0.0, True
        for a, b in zip(("MCP", "PIP", "DIP"), ("PIP", "DIP", "TIP")):
            dist = np.concatenate(
                [
                    np.linalg.norm(tr.points[:, c[f"{d}_{b}"]] - tr.points[:, c[f"{d}_{a}"]], axis=1)
                    for tr, c in zip(trials, cols)
                ]
            )
            dist = dist[np.isfinite(dist)]
            if len(dist) < 20:
                ok = False
                break
            total += float(np.percentile(dist, 5))
        if ok:
            ratios.append(total / sum(NOMINAL_FINGER_LENGTHS_MM[d]))
    if not ratios:
        raise SubjectError("thicknesses cannot be estimated: no finger's markers are seen in enough frames")
    return float(np.median(ratios))


def pending_estimate(subject_dict: dict) -> Subject:
    """A subject whose missing thicknesses are marked for estimation (nominal values until calibration)."""
    d = dict(subject_dict)
    measured = dict(d.get("thickness_mm") or {})
    missing = [lab for lab in THICKNESS_LABELS if lab not in measured]
    if not missing:
        raise SubjectError("every thickness is measured; nothing to estimate (drop --estimate-thickness)")
    for lab in missing:
        measured[lab] = NOMINAL_THICKNESS_MM[lab]
    d["thickness_mm"] = measured
    d[ESTIMATED_KEY] = {"labels": missing, "hand_scale": None}
    return Subject.from_dict(d)


def estimate_for(subject: Subject, trials: list[MarkerData]) -> Subject:
    """The subject with its flagged thicknesses (re)estimated from ``trials``; unflagged ones are kept."""
    labels = estimated_labels(subject)
    if not labels:
        return subject
    scale = hand_scale(trials)
    lo, hi = THICKNESS_RANGE_MM
    thickness = dict(subject.thickness_mm)
    for lab in labels:
        thickness[lab] = round(float(np.clip(NOMINAL_THICKNESS_MM[lab] * scale, lo, hi)), 1)
    extra = dict(subject.extra) | {ESTIMATED_KEY: {"labels": labels, "hand_scale": round(scale, 3)}}
    return replace(subject, thickness_mm=thickness, extra=extra)


def with_estimated_thicknesses(subject_dict: dict, trials: list[MarkerData]) -> Subject:
    """A subject whose missing thickness entries are estimated from the trials (and flagged)."""
    return estimate_for(pending_estimate(subject_dict), trials)


def estimated_labels(subject: Subject) -> list[str]:
    info = subject.extra.get(ESTIMATED_KEY)
    return list(info.get("labels", [])) if isinstance(info, dict) else []
