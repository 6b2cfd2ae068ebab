"""Synthetic trials: joint trajectories, contact postures, and the markers a camera would see.

All trajectories are (frames, 29) states in the internal units (mm, rad).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from handtrack.model.fk import points_many
from handtrack.model.kinematics import HandKinematics
from handtrack.model.layout import (
    FINGERS,
    MARKER_INDEX,
    N_STATES,
    POSITION_POINTS,
    STATE_INDEX,
    finger_state_slice,
)
from handtrack.model.limits import LIMITS_DEG

RATE_HZ = 120.0
_P = {name: 24 + i for i, name in enumerate(POSITION_POINTS)}  # index of a position point in points()


def _deg(values: dict[str, float]) -> np.ndarray:
    q = np.zeros(N_STATES)
    for k, v in values.items():
        q[STATE_INDEX[k]] = np.radians(v)
    return q


REST = _deg(
    {f"{d}_{j}": v for d in FINGERS for j, v in (("MCP_flex", 15), ("PIP_flex", 15), ("DIP_flex", 8))}
    | {"T_TM_flex": 10, "T_TM_abd": 10, "T_MCP_flex": 10, "T_IP_flex": 10}
)
# The simulator keeps to the model's physiological limits (core.model.limits).


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk profile 0 -> 1 over s in [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def root_motion(
    n: int, rng: np.random.Generator, rate_hz: float = RATE_HZ, amp_mm: float = 25.0, amp_deg: float = 12.0
) -> np.ndarray:
    """Slow smooth root translation and rotation around a pose in front of the subject."""
    t = np.arange(n) / rate_hz
    q = np.zeros((n, 6))
    base = np.array([100.0, 300.0, 150.0])
    for i in range(6):
        f1, f2 = rng.uniform(0.05, 0.2), rng.uniform(0.2, 0.45)
        p1, p2 = rng.uniform(0, 2 * np.pi, 2)
        wave = 0.7 * np.sin(2 * np.pi * f1 * t + p1) + 0.3 * np.sin(2 * np.pi * f2 * t + p2)
        q[:, i] = base[i] + amp_mm * wave if i < 3 else np.radians(amp_deg) * wave
    return q


def calibration_trajectory(
    rng: np.random.Generator, duration_s: float = 30.0, rate_hz: float = RATE_HZ, wrist_s: float = 8.0
) -> np.ndarray:
    """Wrist through its range (fingers still) for ``wrist_s``, then every joint moving."""
    n = int(round(duration_s * rate_hz))
    t = np.arange(n) / rate_hz
    q = np.tile(REST, (n, 1))
    q[:, :6] = root_motion(n, rng, rate_hz)
    wf, wd = STATE_INDEX["wrist_flex"], STATE_INDEX["wrist_dev"]
    phase1 = t < wrist_s
    ramp = min_jerk((t - wrist_s) / 1.0)  # 0 during the wrist phase, 1 a second after
    env = np.sin(np.pi * np.clip(t / wrist_s, 0, 1))
    q[:, wf] = np.where(phase1, np.radians(55.0) * np.sin(2 * np.pi * 0.3 * t) * env, 0.0)
    q[:, wd] = np.where(phase1, np.radians(20.0) * np.sin(2 * np.pi * 0.21 * t + 1.0) * env, 0.0)
    # phase 2: every joint moving through much of its range
    spans = {
        "MCP_flex": (35, 35), "MCP_abd": (0, 12), "PIP_flex": (45, 42), "DIP_flex": (30, 28),
    }  # fmt: skip
    targets = {f"{d}_{j}": cs for d in FINGERS for j, cs in spans.items()}
    targets |= {
        "T_TM_flex": (15, 22),
        "T_TM_abd": (20, 20),
        "T_TM_rot": (0, 15),
        "T_MCP_flex": (25, 22),
        "T_IP_flex": (30, 28),
    }
    targets |= {"wrist_flex": (0, 15), "wrist_dev": (0, 8)}
    for name, (centre, amp) in targets.items():
        i = STATE_INDEX[name]
        f = rng.uniform(0.25, 0.6)
        ph = rng.uniform(0, 2 * np.pi)
        moving = np.radians(centre + amp * np.sin(2 * np.pi * f * (t - wrist_s) + ph))
        q[:, i] = np.where(phase1, q[:, i], (1 - ramp) * q[:, i] + ramp * moving)
    return q


def _bounds(names: list[str]) -> list[tuple[float, float]]:
    return [tuple(np.radians(LIMITS_DEG[n])) for n in names]


def contact_posture(kin: HandKinematics, digit: str, rng: np.random.Generator) -> np.ndarray:
    """A posture with the thumb's fingertip sphere touching ``digit``'s pad.

    Solves, with SLSQP, for the finger and thumb angles closest to a nominal pinch posture
    such that the thumb tip centre lies at half the sum of the tip thicknesses along the
    palmar normal of the finger's distal phalanx, then polishes the contact with Newton
    steps to 1e-9 mm.
    """
    model = kin.model
    k = FINGERS.index(digit)
    fs, ts = finger_state_slice(digit), finger_state_slice("T")
    idx = np.r_[np.arange(N_STATES)[fs], np.arange(N_STATES)[ts]]
    names = [list(STATE_INDEX)[i] for i in idx]
    nominal = REST.copy()
    nominal[fs] = np.radians([30 + 8 * k, 2.0, 35 + 8 * k, 15]) + np.radians(rng.normal(0, 4, 4))
    nominal[ts] = np.radians([30 + 6 * k, 35 + 4 * k, 15 + 3 * k, 15, 10]) + np.radians(rng.normal(0, 4, 5))
    gap = model.tip_radius_mm("T") + model.tip_radius_mm(digit)

    def residual(x: np.ndarray) -> np.ndarray:
        q = nominal.copy()
        q[idx] = x
        p = kin.points(q)
        tip = p[_P[f"{digit}_tip"]]
        pad_normal = tip - p[MARKER_INDEX[f"{digit}_TIP"]]
        pad_normal /= np.linalg.norm(pad_normal)
        return p[_P["T_tip"]] - (tip + gap * pad_normal)

    x0 = nominal[idx]
    res = minimize(
        lambda x: float(np.sum((x - x0) ** 2)),
        x0,
        jac=lambda x: 2 * (x - x0),
        method="SLSQP",
        bounds=_bounds(names),
        constraints=[{"type": "eq", "fun": residual}],
        options={"maxiter": 300, "ftol": 1e-12},
    )
    x = res.x
    n_f = fs.stop - fs.start
    for _ in range(20):  # Newton polish on the thumb angles only
        r = residual(x)
        if np.linalg.norm(r) < 1e-9:
            break
        jac = np.empty((3, 5))
        for j in range(5):
            dx = np.zeros_like(x)
            dx[n_f + j] = 1e-7
            jac[:, j] = (residual(x + dx) - residual(x - dx)) / 2e-7
        x[n_f:] -= np.linalg.lstsq(jac, r, rcond=None)[0]
    if np.linalg.norm(residual(x)) > 1e-6:
        raise RuntimeError(
            f"simulator: no thumb-{digit} contact posture found ({np.linalg.norm(residual(x)):.3g} mm off)"
        )
    q = nominal.copy()
    q[idx] = x
    return q


@dataclass(frozen=True)
class Contact:
    digit: str
    start_frame: int  # first frame in contact
    end_frame: int  # first frame after contact
    distance_mm: float  # tip-centre distance during contact (half the sum of tip thicknesses)


def pinch_trajectory(
    kin: HandKinematics,
    rng: np.random.Generator,
    reps: int = 5,
    rate_hz: float = RATE_HZ,
    move_s: float = 0.45,
    hold_s: float = 1.0,
    pause_s: float = 0.15,
) -> tuple[np.ndarray, list[Contact]]:
    """Thumb tip to each finger tip ``reps`` times (index, middle, ring, little), holding each contact."""
    segments: list[np.ndarray] = []
    contacts: list[Contact] = []
    n_move, n_hold, n_pause = (int(round(s * rate_hz)) for s in (move_s, hold_s, pause_s))
    frame = 0
    lead = np.tile(REST, (n_pause * 2, 1))
    segments.append(lead)
    frame += len(lead)
    for digit in FINGERS:
        for _ in range(reps):
            qc = contact_posture(kin, digit, rng)
            s = min_jerk(np.arange(n_move) / (n_move - 1))[:, None]
            go = REST + s * (qc - REST)
            hold = np.tile(qc, (n_hold, 1))
            back = qc + s * (REST - qc)
            rest = np.tile(REST, (n_pause, 1))
            segments += [go, hold, back, rest]
            contacts.append(
                Contact(
                    digit,
                    frame + n_move,
                    frame + n_move + n_hold,
                    kin.model.tip_radius_mm("T") + kin.model.tip_radius_mm(digit),
                )
            )
            frame += 2 * n_move + n_hold + n_pause
    q = np.concatenate(segments)
    # root and wrist keep moving slowly throughout: tip-to-tip distance does not depend on them
    q[:, :6] = root_motion(len(q), rng, rate_hz, amp_mm=15.0, amp_deg=8.0)
    t = np.arange(len(q)) / rate_hz
    q[:, STATE_INDEX["wrist_flex"]] = np.radians(10 * np.sin(2 * np.pi * 0.1 * t))
    q[:, STATE_INDEX["wrist_dev"]] = np.radians(5 * np.sin(2 * np.pi * 0.07 * t + 0.5))
    return q, contacts


_GRASPS_DEG = {  # (finger MCP, PIP, DIP), (thumb TM flex, abd, rot, MCP, IP)
    "bottle": ((45, 55, 30), (30, 45, 10, 20, 20)),
    "jar_lid": ((35, 40, 25), (20, 55, 5, 10, 15)),
    "pen": ((40, 60, 30), (35, 30, 15, 25, 30)),
    "key": ((55, 75, 40), (10, 20, 0, 20, 25)),
    "scissors": ((30, 45, 20), (25, 35, 10, 30, 35)),
}


def grasp_trajectory(rng: np.random.Generator, reps: int = 1, rate_hz: float = RATE_HZ) -> np.ndarray:
    """Reach, open, grasp, hold and release five objects, with the forearm travelling forward and back."""
    n_m, n_h = int(0.6 * rate_hz), int(1.0 * rate_hz)
    opened = REST.copy()
    for d in FINGERS:
        opened[finger_state_slice(d)] = np.radians([-5, 0, 5, 2])
    for d, a in zip(FINGERS, (8, 2, -4, -10)):
        opened[STATE_INDEX[f"{d}_MCP_abd"]] = np.radians(a)
    opened[finger_state_slice("T")] = np.radians([-5, 45, 0, 0, 0])
    segs = [np.tile(REST, (n_m // 2, 1))]
    reach = []
    s = min_jerk(np.arange(n_m) / (n_m - 1))[:, None]
    for _ in range(reps):
        for fing, thumb in _GRASPS_DEG.values():
            g = REST.copy()
            for d in FINGERS:
                jitter = rng.normal(0, 4, 3)
                g[finger_state_slice(d)] = np.radians(
                    [fing[0] + jitter[0], 0, fing[1] + jitter[1], fing[2] + jitter[2]]
                )
            g[finger_state_slice("T")] = np.radians(np.array(thumb) + rng.normal(0, 3, 5))
            part = [REST + s * (opened - REST), opened + s * (g - opened), np.tile(g, (n_h, 1)), g + s * (REST - g)]
            segs += part
            reach.append(sum(len(p) for p in part))
    q = np.concatenate(segs)
    q[:, :6] = root_motion(len(q), rng, rate_hz, amp_mm=10.0, amp_deg=6.0)
    start = n_m // 2
    for length in reach:  # forearm travels 120 mm forward to each object and back
        w = np.sin(np.pi * np.arange(length) / length) ** 2
        q[start : start + length, 1] += 120.0 * w
        start += length
    return q


def flexion_trajectory(rng: np.random.Generator, cycles: int = 5, rate_hz: float = RATE_HZ) -> np.ndarray:
    """Each finger in turn flexed through much of its range and extended again, ``cycles`` times, as the real
    Qualisys flexion trials do (``../shared/realdata/``; ``benchmarks/motion_predictability.py`` measures both).

    The pinch and grasp move slowly and smoothly (the fingers' flexions at 36 deg/s RMS, 239 deg/s^2 RMS of
    acceleration) and the real flexions do not (102 deg/s, about 8300 deg/s^2): this is the simulator's trial that
    moves as they do. Each half-cycle is a minimum-jerk movement of 0.2-0.5 s to a depth drawn anew (MCP 55-85,
    PIP 60-95, DIP 35-60 deg; back to -5..10, 0..10, 0..8), with holds of 0-0.3 s; the PIP and DIP start up to
    60 ms after the MCP, and the neighbouring fingers follow a part of it (5-20 %, ring and little 20-35 % of each
    other: the fingers' enslaving). The thumb rests; the forearm drifts slowly."""
    depth = {"MCP_flex": (55, 85), "PIP_flex": (60, 95), "DIP_flex": (35, 60)}
    back = {"MCP_flex": (-5, 10), "PIP_flex": (0, 10), "DIP_flex": (0, 8)}
    pieces: list[np.ndarray] = [np.tile(REST, (int(0.5 * rate_hz), 1))]
    for d in FINGERS:
        follow = {e: rng.uniform(0.2, 0.35) if {d, e} == {"R", "L"} else rng.uniform(0.05, 0.2) for e in FINGERS}
        joints = [f"{d}_{j}" for j in depth]
        start = REST[[STATE_INDEX[j] for j in joints]]
        for _ in range(cycles):
            for targets in (depth, back):
                goal = np.radians([rng.uniform(*targets[j.split("_", 1)[1]]) for j in joints])
                n_move, n_hold = int(rng.uniform(0.2, 0.5) * rate_hz), int(rng.uniform(0.0, 0.3) * rate_hz)
                lags = np.concatenate([[0.0], rng.uniform(0.0, 0.06, 2) * rate_hz])  # frames: PIP, DIP after MCP
                t = np.arange(n_move + n_hold)[:, None]
                s = min_jerk((t - lags[None, :]) / max(n_move - lags.max(), 1.0))
                seg = np.tile(REST, (len(t), 1))
                moved = start + s * (goal - start)  # (frames, 3)
                for e in FINGERS:
                    share = 1.0 if e == d else (follow[e] if abs(FINGERS.index(e) - FINGERS.index(d)) == 1 else 0.0)
                    for k, j in enumerate(joints):
                        i = STATE_INDEX[f"{e}_{j.split('_', 1)[1]}"]
                        seg[:, i] = REST[i] + share * (moved[:, k] - REST[STATE_INDEX[j]])
                pieces.append(seg)
                start = goal
        ease = min_jerk(np.arange(int(0.4 * rate_hz))[:, None] / (0.4 * rate_hz))
        last = pieces[-1][-1]
        pieces.append(last + ease * (REST - last))  # back to rest before the next finger
    q = np.concatenate(pieces)
    for n in [f"{e}_{j}" for e in FINGERS for j in depth]:
        i = STATE_INDEX[n]
        lo, hi = np.radians(LIMITS_DEG[n])
        q[:, i] = np.clip(q[:, i], lo, hi)
    q[:, :6] = root_motion(len(q), rng, rate_hz, amp_mm=10.0, amp_deg=6.0)
    return q


def placement_shift(
    kin: HandKinematics, q: np.ndarray, offsets: np.ndarray, base: np.ndarray | None = None
) -> np.ndarray:
    """(T, M, 3) where markers placed ``offsets`` (M, 3) off their model positions go, as a shift of each marker.

    The offsets are fixed on the skin: in each marker's own frame (x across the digit, y along it, z dorsal),
    so they turn with the segment the marker rides. ``base``: ``kin.points_many(q)`` when the caller has it.
    """
    if not np.any(offsets):
        return np.zeros((len(q), kin.n_markers, 3))
    local = kin.arrays.point_local.copy()
    local[: kin.n_markers] += offsets
    out = np.empty((len(q), len(local), 3))
    points_many(np.ascontiguousarray(q, dtype=np.float64), kin.arrays._replace(point_local=local), out)
    base = kin.points_many(q) if base is None else base
    return out[:, : kin.n_markers] - base[:, : kin.n_markers]


def occlusion_shares(kin: HandKinematics) -> np.ndarray:
    """Each marker's missing fraction as a multiple of ``observe``'s ``occlusion``, as real grasping loses them.

    In the QTM glove recording of ../shared/realdata/ (60 s) only fingertips have gaps: the thumb's in 8 % of
    frames, the middle and ring tips' in 1.3 and 0.7 %, in gaps of 16-57 frames at 100 Hz. Here the thumb tip
    is 4x, the finger tips 1.5x, and every other digit or palm marker 0.5x. The last is our choice, not the
    recording's: it keeps hidden knuckles in the test. With the default 3 % that is 12 %, 4.5 % and 1.5 %."""
    share = np.full(kin.n_markers, 0.5)
    ms = kin.marker_set
    for d in "TIMRL":
        tip = ms.digit_markers(d)[-1].label
        share[ms.index[tip]] = 4.0 if d == "T" else 1.5
    return share


def observe(
    kin: HandKinematics,
    q: np.ndarray,
    rng: np.random.Generator,
    noise_mm: float = 0.4,
    offset_mm: float = 0.3,
    occlusion: float = 0.03,
    clear_start: int = 12,
    truth: np.ndarray | None = None,
    tips_first: bool = False,
    placement: dict | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """What a camera system records: markers + placement offsets fixed on the skin + noise, with occlusion bursts.

    ``placement``: one session's markers, placed once: the first trial observed with it keeps its draw of the
    offsets there (``placement["offsets"]``), and the later ones use that instead of their own (which is still
    drawn, so their noise and occlusions are what they would have been). Without it each trial has a placement of
    its own, as if every marker were taken off and stuck on again between trials.

    Returns (markers (T, M, 3) with NaN for occluded samples, true points (T, M + 21, 3)); M is
    the model's marker count (24 for the protocol). Occlusions come in bursts of 6-48 frames on
    digit (and palm) markers (``occlusion`` is the expected fraction of missing samples) and rarely
    on one root (bracelet) marker at a time; the first ``clear_start`` frames are kept complete.
    """
    model_pts = kin.points_many(q) if truth is None else None
    truth = model_pts if truth is None else truth  # or the points of a hand outside the model family
    n = len(q)
    n_markers, k = kin.n_markers, len(kin.marker_set.root)
    obs = truth[:, :n_markers].copy()
    offsets = rng.normal(0.0, offset_mm, (n_markers, 3))
    offsets[:k] = 0.0  # the bracelet is a rigid, known rectangle (other root markers: learned as placed)
    if placement is not None:
        offsets = placement.setdefault("offsets", offsets)
    obs += placement_shift(kin, q, offsets, model_pts) + rng.normal(0.0, noise_mm, obs.shape)
    if occlusion > 0:
        lo_len, hi_len = (19, 69) if tips_first else (6, 49)
        mean_len = 0.5 * (lo_len + hi_len - 1)
        share = occlusion_shares(kin) if tips_first else None
        for m in range(n_markers):
            frac = occlusion / 6 if m < k else (occlusion if share is None else occlusion * share[m])
            for _ in range(rng.poisson(frac * (n - clear_start) / mean_len)):
                length = int(rng.integers(lo_len, hi_len))
                start = int(rng.integers(clear_start, max(clear_start + 1, n - length)))
                obs[start : start + length, m] = np.nan
        # never lose two bracelet markers at once: of any overlap, only the first stays lost
        lost = np.isnan(obs[:, :k, 0])
        for t in np.flatnonzero(lost.sum(axis=1) > 1):
            for m in np.flatnonzero(lost[t])[1:]:
                obs[t, m] = truth[t, m] + rng.normal(0.0, noise_mm, 3)
    return obs, truth


def arch_motion(q: np.ndarray, rng: np.random.Generator, rate_hz: float = RATE_HZ, flat_s: float = 0.0) -> np.ndarray:
    """The palm arch's angle (T,; rad) over a trajectory ``q``: the ulnar palm cups as the ring and little fingers
    close (up to a peak of 20-30 deg of CMC5 when they are closed 70 deg at MCP and PIP), plus a slow cupping of
    its own (a third of the peak), so the arch is not only a function of the fingers; flat (0) with the fingers
    open and the slow part at its low. ``flat_s``: the palm is held flat for that long first, then eases in over
    a second (a calibration trial starts with the hand flat: "0 = flat palm as calibrated")."""
    names = ("R_MCP_flex", "R_PIP_flex", "L_MCP_flex", "L_PIP_flex")
    closed = np.clip(q[:, [STATE_INDEX[n] for n in names]].mean(axis=1) / np.radians(70.0), 0.0, 1.0)
    peak = rng.uniform(20.0, 30.0)
    t = np.arange(len(q)) / rate_hz
    slow = 0.5 * (1.0 - np.cos(2 * np.pi * rng.uniform(0.08, 0.15) * t))
    ease = min_jerk(np.clip(t - flat_s, 0.0, 1.0)) if flat_s > 0 else 1.0
    return np.radians(np.clip(peak * (0.7 * closed + 0.3 * slow) * ease, 0.0, peak))
