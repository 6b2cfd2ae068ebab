"""Refinement of the geometric calibration: a bundle adjustment of the whole hand model.

Unknowns: the shared model parameters (wrist centre relative to the bracelet, digit bases,
finger abduction axes, the thumb's rest frame, 15 link lengths, each digit marker's offset across its
digit, each digit's marker depth, each joint marker's offset along its digit) and, for each frame used,
the 23 wrist and digit angles. Residuals: the 20 digit markers (and any palm markers, whose
palm-frame positions are then unknowns too) in canonical root coordinates. Solved with Levenberg-Marquardt on the normal equations, eliminating the
per-frame angles with the Schur complement (per-frame Jacobians are the model's analytic
ones; the shared-parameter Jacobian is by central differences). Markers with large residuals
are down-weighted (Huber), so a few glitches cannot drag the model.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from handtrack.model.kinematics import HandKinematics, rotvec_matrix
from handtrack.model.layout import DIGITS, FINGERS, N_STATES
from handtrack.model.limits import CALIBRATION_MARGIN_DEG, state_bounds
from handtrack.model.params import DigitGeometry, HandModel, PalmArch, finger_rest_rotation
from handtrack.model.tree import matrix_rotvec

N_ANGLES = 23  # states 6..28; 24 with the palm arch (its state, 29, is last)
# The palm arch (params.PalmArch). Its joint centres are not identifiable from a trial: moving a CMC centre along
# its metacarpal trades the lever against the angle. They come from anatomy: the 4th and 5th CMC joints sit at
# the metacarpal bases, beyond the distal carpal row, about 0.3 of the way from the wrist's centre (in the head
# of the capitate) to the MCP centres (metacarpals IV-V are about 0.7 of that distance). The axis's obliquity in
# the palm plane (0: along the palm's x, the MCP line: a pure flexion of the metacarpals; 90: along the palm's y, a
# roll of the ulnar palm about the hand's long axis) and CMC4/CMC5 are fitted about broad priors: the published
# axes are oblique, and the real Qualisys hands' fits came out 50-90 deg, which no narrower prior would hold.
ARCH_CENTRE_FRACTION = 0.3
ARCH_RATIO0, ARCH_RATIO_SD = 0.5, 0.15  # CMC4 moves about half as much as CMC5
ARCH_OBLIQUITY0, ARCH_OBLIQUITY_SD = np.radians(45.0), np.radians(30.0)
# The wrist's deviation axis distal of its flexion axis (HandModel.wrist_dev_offset_mm), where the trial shows it
# (calibrate.WRIST_PHASE_*): a prior about the paper's one centre, 5 mm SD as the wrist centre's own
# (WRIST_PRIOR_SD_MM), and a wall within the carpus, both our judgement and not published figures: an offset past
# the wall would be explaining some other misfit rather than the wrist.
WRIST_OFFSET_SD_MM = 5.0
WRIST_OFFSET_RANGE_MM = (-10.0, 15.0)
# A marker's offset across its digit is fitted with a prior: markers are placed on the dorsal midline by eye,
# about 1 mm either side (the population simulator's spread). The prior decides only what the trial cannot: a
# common offset of all of a digit's markers is the same as moving the digit's base sideways, and the prior puts
# it in the base (the smallest offsets that fit). Weighted as one coordinate of a marker with 0.5 mm noise.
PLACEMENT_SD_MM = 1.0
# Beyond this a marker is on the side of the digit (digits are 14-20 mm wide), or carries another marker's label,
# or the model misfits there (a palm that arches, a thumb base that moves): a steep wall stops the offset there
# rather than let it explain what is not a placement, and the residual shows the misfit.
LATERAL_MAX_MM = 4.0
WALL = 1e4  # weight of the squared overshoot past a wall (here and DEPTH_RANGE_MM), in the residuals' mm^2
MARKER_NOISE_MM = 0.5
LATERAL_STEP_MM = 1e-3
# How deep a digit's joint centres lie below its markers: half the caliper thickness plus the marker height, as
# the paper has it, corrected by one depth per digit (added to each of its markers' distance from its joint or
# fingertip centre). The trial shows it where the digit's joints move: a joint marker turns about its joint at half
# the joint's angle while the next segment's markers turn at the whole, so the two radii separate. Where the digit
# does not move, the prior (the thickness, 2 mm SD: a joint's centre is not exactly mid-thickness, and an unknown
# marker height or thicknesses estimated from hand size are off by a few mm) holds it. On the real Qualisys trials
# (thicknesses estimated, no marker height published) the thumbs' markers fit 0.8-1.2 mm better with it (the worst
# trial's 3.8 -> 2.6 mm RMS), and most digits' depths come out 1-5 mm: the markers' height, most likely.
DEPTH_SD_MM = 2.0
# A marker's centre lies at most a few mm nearer its joint than half the thickness (skin and the marker's base are
# compressible, not the bone), and at most a marker's height (up to about 6 mm for hand markers on a base) farther.
# Past that the depth would be explaining some other misfit (a real fit reached -25 mm where the thumb pulled the
# hand): a wall, as for the offsets across the digit.
DEPTH_RANGE_MM = (-2.0, 6.0)
# A joint marker's placement along its digit, off the joint line (``HandModel.marker_along_mm``): fitted with a
# prior, as the offsets across it. Where the joint moves, the marker's path shows it: the offset turns with the
# distal segment, the marker's height over the joint at half the angle. Where it does not, the prior keeps the
# marker over the joint and the link length takes the spacing. The prior is narrower than across the digit's
# (PLACEMENT_SD_MM) and the wall nearer (LATERAL_MAX_MM), though by eye a joint line is no easier to find than the
# dorsal midline: with 1.5 mm and 6 mm most real offsets ran to the walls and one subject's links across its 18
# trials scattered (mean SD 2.5 -> 4.2 mm); with these, 2.6 (README, the population section).
ALONG_SD_MM = 0.5
ALONG_MAX_MM = 3.0
LATERAL_START = 3 + 1 + 3 * 4 + 2 * 4 + 3 + 15  # after the wrist, bases, finger axes, thumb frame and lengths
TILTS = slice(16, 24)  # each finger's abduction axis, tilted from the palm's normal (two angles, rad)
# The abduction axis is held near the palm's normal (SD 10 deg) where the trial does not show it: its tilt about the
# flexion axis moves the finger's zero flexion (the wrist-MCP line projected on the plane normal to it) and nothing
# else while the finger does not abduct, so a trial flexing one finger would leave that finger's MCP zero to noise
# (a real little finger's MCP read -48 deg at rest where its marker lines read -11).
ABD_TILT_SD = np.radians(10.0)
# The wrist centre where the trial never turns the wrist with the fingers still (Packing.centre_prior_mm): its
# estimate from the root markers holds it (forearm markers: 10 mm distal and 5 mm palmar of the distal ones'
# centroid, the styloids for the Qualisys set; a bracelet: a typical wrist). 5 mm SD is our judgement of how far a
# wrist's centre of rotation may sit from that (it lies between the styloids and moves with the wrist's angle), not
# a published figure; whatever wrist motion the trial shows outweighs it.
WRIST_PRIOR_SD_MM = 5.0
# A finger whose MCP the trial barely moves (Packing.held): the trial cannot place its base joint, its abduction
# axis, how deep its joint centres lie or where its markers sit across it (a still finger's four markers are fitted
# by a whole family of those, its angles compensating). Left free, the bundle adjustment wandered along that family
# into the walls: on population subjects 0-5 with the ring and little fingers held still through the calibration
# trial, their depths went to -2 mm (truth +2), an MCP marker 4 mm off the midline, MCP abduction 6-16 deg off, and
# their bases 3-6 mm too near the middle finger's, where the geometric estimate had them within about 1 mm. So they
# are held where the geometric method and the priors put them, these SDs small enough to hold them and large
# enough to keep the normal equations well conditioned: base (mm), abduction-axis tilt (rad), depth (mm),
# offset across the digit (mm).
STILL_FINGER_SD = {"base": 0.3, "tilt": 0.01, "depth": 0.2, "lateral": 0.2, "along": 0.2}
_LO, _HI = (b[6:] for b in state_bounds(widen_deg=CALIBRATION_MARGIN_DEG))  # (24,): slice [:n] for 23


def n_angles(model: HandModel) -> int:
    """Per-frame angles of the fit: the wrist and digits' 23, and the arch's with the arch."""
    return N_ANGLES + (model.arch is not None)


def arch_of(bases: dict[str, np.ndarray], obliquity: float, ratio: float) -> PalmArch:
    """The palm arch of a hand with these MCP centres (palm frame, the wrist centre at the origin)."""
    centre = {d: tuple(float(v) for v in ARCH_CENTRE_FRACTION * np.asarray(bases[d], float)) for d in ("R", "L")}
    return PalmArch(centre, (float(np.cos(obliquity)), float(-np.sin(obliquity)), 0.0), float(ratio))


def arch_obliquity(arch: PalmArch) -> float:
    """The angle of the arch's axis from the palm's x in the palm plane (positive: its ulnar end proximal)."""
    return float(np.arctan2(-arch.axis[1], arch.axis[0]))


def observed_rows(model: HandModel) -> np.ndarray:
    """Rows of the model's markers the fit uses: the 20 digit markers, then any palm markers."""
    ms = model.marker_set
    return np.r_[np.arange(ms.digit_slice.start, ms.digit_slice.stop), np.array(ms.palm_rows, dtype=int)]


@dataclass(frozen=True)
class Packing:
    """Maps a flat parameter vector to a right-hand :class:`HandModel` (canonical frame)."""

    template: HandModel
    abd_axis0: dict[str, np.ndarray]
    thumb_rot0: np.ndarray
    arch: bool = False  # the palm arch's obliquity and ratio (less their priors' centres) are the vector's last two
    # where the trial never turned the wrist with the fingers still, its centre is not identified (with the digit
    # bases it is a gauge, and it sets where the wrist-MCP lines, the fingers' flexion zeros, point): held then at
    # this anatomical estimate (canonical root coordinates, the bracelet centre's position) with WRIST_PRIOR_SD_MM
    centre_prior_mm: tuple[float, float, float] | None = None
    # parameters held at a value, as (index in the vector, value, SD): a still finger's (STILL_FINGER_SD)
    held: tuple[tuple[int, float, float], ...] = ()
    # per digit marker (observed order), how many times the placement prior's weight it is held with (empty: once
    # each); calibrate.placement_weights sets it for a digit whose markers misfit
    placement_weight: tuple[float, ...] = ()
    # the wrist's deviation-axis offset (mm) is an unknown too, after the palm markers (before the arch's two)
    wrist_offset: bool = False

    def still_digit(self, d: str, x0: np.ndarray) -> tuple[tuple[int, float, float], ...]:
        """The entries of ``held`` for digit ``d``, at the vector ``x0``'s values: its base joint's centre, the
        orientation of its joint axes (a finger's abduction axis; the thumb's rest frame), its marker depth and its
        markers' offsets across and along it."""
        if d == "M":
            base = [3]  # the middle finger's base: its distance along y alone (the palm frame's gauge)
        else:
            start = 4 + 3 * ("T", "I", "R", "L").index(d)  # after the wrist centre and the middle finger's y
            base = [start, start + 1, start + 2]
        if d == "T":  # the thumb's rest frame: a rotation vector after the fingers' tilts, held as tightly
            axes = [TILTS.stop + j for j in range(3)]
        else:
            axes = [TILTS.start + 2 * FINGERS.index(d) + j for j in (0, 1)]
        kinds = [(i, "base") for i in base] + [(i, "tilt") for i in axes]
        kinds += [(self.depth.start + DIGITS.index(d), "depth")]
        kinds += [(self.lateral.start + j, "lateral") for j, lab in enumerate(self.digit_labels) if lab[0] == d]
        kinds += [(self.along.start + j, "along") for j, lab in enumerate(self.along_labels) if lab[0] == d]
        return tuple((i, float(x0[i]), STILL_FINGER_SD[kind]) for i, kind in kinds)

    def _tail(self) -> int:
        """Where the optional parameters start: after the palm markers."""
        return self.along.stop + 3 * len(self.template.palm_markers_mm)

    def size(self) -> int:
        return self._tail() + (2 if self.arch else 0) + (1 if self.wrist_offset else 0)

    @property
    def wrist_offset_param(self) -> slice:
        """Where the wrist's deviation-axis offset sits (empty without it): after the palm markers."""
        n = self._tail()
        return slice(n, n + 1) if self.wrist_offset else slice(n, n)

    @property
    def arch_params(self) -> slice:
        n = self.wrist_offset_param.stop
        return slice(n, n + 2) if self.arch else slice(n, n)

    @functools.cached_property
    def digit_labels(self) -> tuple[str, ...]:
        return self.template.marker_set.digit_labels

    @property
    def lateral(self) -> slice:
        """Where the digit markers' offsets across the digit sit in the vector (one per marker, observed order)."""
        return slice(LATERAL_START, LATERAL_START + len(self.digit_labels))

    @property
    def depth(self) -> slice:
        """Where the digits' marker depths sit in the vector (one per digit, DIGITS order), after the offsets."""
        return slice(self.lateral.stop, self.lateral.stop + len(DIGITS))

    @functools.cached_property
    def along_labels(self) -> tuple[str, ...]:
        """The joint (skin-stretch) markers, observed order: the ones with an offset along the digit."""
        ms = self.template.marker_set
        return tuple(m.label for d in DIGITS for m in ms.digit_markers(d) if m.joint >= 0)

    @functools.cached_property
    def along_rows(self) -> np.ndarray:
        """For each of ``along_labels``, its row among the observed digit markers."""
        return np.array([self.digit_labels.index(lab) for lab in self.along_labels], dtype=int)

    @property
    def along(self) -> slice:
        """Where the joint markers' offsets along the digit sit in the vector (``along_labels``), after the depths."""
        return slice(self.depth.stop, self.depth.stop + len(self.along_labels))

    @functools.cached_property
    def depth_digit(self) -> np.ndarray:
        """For each digit marker (observed order), the index of its digit's depth in DIGITS."""
        ms = self.template.marker_set
        return np.array([k for k, d in enumerate(DIGITS) for _ in ms.digit_markers(d)], dtype=int)

    def initial(self) -> np.ndarray:
        m = self.template
        x = [np.asarray(m.bracelet_centre_mm), [m.digits["M"].base_mm[1]]]
        x += [np.asarray(m.digits[d].base_mm) for d in ("T", "I", "R", "L")]
        x += [_tilt(self.abd_axis0[d], rotvec_matrix(m.digits[d].base_rotvec)[:, 2]) for d in FINGERS]
        x += [np.zeros(3)]
        x += [np.asarray(m.digits[d].lengths_mm) for d in DIGITS]
        x += [np.array([m.marker_lateral_mm.get(lab, 0.0) for lab in self.digit_labels])]
        first = {d: m.marker_set.digit_markers(d)[0].label for d in DIGITS}
        x += [np.array([m.marker_depth_mm.get(first[d], 0.0) for d in DIGITS])]
        x += [np.array([m.marker_along_mm.get(lab, 0.0) for lab in self.along_labels])]
        x += [np.asarray(p, float) for p in m.palm_markers_mm.values()]
        if self.wrist_offset:
            x += [np.array([m.wrist_dev_offset_mm])]
        if self.arch:
            a = m.arch
            x += [np.zeros(2) if a is None else np.array([arch_obliquity(a) - ARCH_OBLIQUITY0, a.ratio - ARCH_RATIO0])]
        return np.concatenate(x)

    def model(self, x: np.ndarray) -> HandModel:
        m = self.template
        i = 0
        centre = x[0:3]
        i = 3
        bases = {"M": np.array([0.0, x[i], 0.0])}
        i += 1
        for d in ("T", "I", "R", "L"):
            bases[d] = x[i : i + 3]
            i += 3
        digits = {}
        tilts = {}
        for d in FINGERS:
            tilts[d] = x[i : i + 2]
            i += 2
        thumb_dr = x[i : i + 3]
        i += 3
        lengths = {d: x[i + 3 * k : i + 3 * k + 3] for k, d in enumerate(DIGITS)}
        i += 15
        lateral = dict(zip(self.digit_labels, map(float, x[self.lateral])))
        depth = {lab: float(x[self.depth][k]) for lab, k in zip(self.digit_labels, self.depth_digit)}
        along = dict(zip(self.along_labels, map(float, x[self.along])))
        i = self.along.stop
        palm = {lab: tuple(x[i + 3 * k : i + 3 * k + 3]) for k, lab in enumerate(m.palm_markers_mm)}
        for d in FINGERS:
            axis = rotvec_matrix([tilts[d][0], tilts[d][1], 0.0]) @ self.abd_axis0[d]
            rot = finger_rest_rotation(bases[d], axis)
            digits[d] = DigitGeometry(tuple(bases[d]), tuple(matrix_rotvec(rot)), tuple(lengths[d]))
        thumb = matrix_rotvec(rotvec_matrix(thumb_dr) @ self.thumb_rot0)
        digits["T"] = DigitGeometry(tuple(bases["T"]), tuple(thumb), tuple(lengths["T"]))
        arch = None
        if self.arch:
            oblique, dratio = x[self.arch_params]
            arch = arch_of(bases, ARCH_OBLIQUITY0 + float(oblique), ARCH_RATIO0 + float(dratio))
        offset = float(x[self.wrist_offset_param][0]) if self.wrist_offset else m.wrist_dev_offset_mm
        return replace(
            m,
            hand="right",
            bracelet_centre_mm=tuple(centre),
            digits=digits,
            palm_markers_mm=palm,
            marker_lateral_mm=lateral,
            marker_depth_mm=depth,
            marker_along_mm=along,
            arch=arch,
            wrist_dev_offset_mm=offset,
        )


def _tilt(axis0: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(tx, ty): the rotation vector (tx, ty, 0) that turns ``axis0`` (the palm's normal, z) onto ``axis``."""
    if not np.allclose(axis0, (0.0, 0.0, 1.0)):
        raise ValueError("abduction axes are tilted from the palm's normal")
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    s = float(np.hypot(a[0], a[1]))
    if s < 1e-12:
        return np.zeros(2)
    angle = float(np.arctan2(s, a[2]))
    return angle * np.array([-a[1], a[0]]) / s


def _walls(packing: Packing, n_p: int) -> tuple[np.ndarray, np.ndarray]:
    """Per parameter, the range past which a steep wall holds it (infinite for most): the marker offsets
    across the digit (LATERAL_MAX_MM either side), the digits' marker depths (DEPTH_RANGE_MM), the joint markers'
    offsets along the digit (ALONG_MAX_MM) and the wrist's deviation-axis offset (WRIST_OFFSET_RANGE_MM)."""
    lo, hi = np.full(n_p, -np.inf), np.full(n_p, np.inf)
    lo[packing.lateral], hi[packing.lateral] = -LATERAL_MAX_MM, LATERAL_MAX_MM
    lo[packing.depth], hi[packing.depth] = DEPTH_RANGE_MM
    lo[packing.along], hi[packing.along] = -ALONG_MAX_MM, ALONG_MAX_MM
    lo[packing.wrist_offset_param], hi[packing.wrist_offset_param] = WRIST_OFFSET_RANGE_MM
    return lo, hi


def _overshoot(x: np.ndarray, walls: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """How far (signed) each parameter is past its wall (0 inside)."""
    return x - np.clip(x, *walls)


def _prior_cost(x: np.ndarray, prior: np.ndarray, walls: tuple[np.ndarray, np.ndarray], mean: np.ndarray) -> float:
    return float(prior @ (x - mean) ** 2 + WALL * np.sum(_overshoot(x, walls) ** 2))


def _predict(model: HandModel, angles: np.ndarray) -> np.ndarray:
    """Digit (and palm) markers (T, 20 + P, 3) in canonical root coordinates for per-frame angles (T, 23 or 24)."""
    q = np.zeros((len(angles), N_STATES))
    q[:, 6 : 6 + angles.shape[1]] = angles
    pts = HandKinematics(model).points_many(q)[:, observed_rows(model)]
    return pts - np.asarray(model.bracelet_centre_mm)


def solve_angles(
    model: HandModel, observed: np.ndarray, start: np.ndarray, iterations: int = 12
) -> tuple[np.ndarray, np.ndarray]:
    """Frame-wise least-squares inverse kinematics (LM), warm-started frame to frame.

    ``observed`` (T, 20 + P, 3) canonical root coordinates, NaN where missing. Returns the angles
    (T, 23; 24 with the arch) and the RMS marker residual per frame (T,).
    """
    kin = HandKinematics(model)
    rows = observed_rows(model)
    centre = np.asarray(model.bracelet_centre_mm)
    na = n_angles(model)
    lo, hi = _LO[:na], _HI[:na]
    q = np.zeros(N_STATES)
    q[6 : 6 + na] = start
    out = np.empty((len(observed), na))
    rms = np.empty(len(observed))
    for t, obs in enumerate(observed):
        ok = np.isfinite(obs).all(axis=1)
        lam = 1e-3
        pts, jac = kin.markers_and_jacobian(q)
        r = (pts[rows] - centre - obs)[ok].reshape(-1)
        cost = float(r @ r)
        for _ in range(iterations):
            a = jac[rows][ok][:, :, 6 : 6 + na].reshape(-1, na)
            h = a.T @ a
            step = np.linalg.solve(h + lam * np.diag(np.diag(h) + 1e-9), -(a.T @ r))
            trial = q.copy()
            trial[6 : 6 + na] = np.clip(q[6 : 6 + na] + step, lo, hi)
            pts, jac_t = kin.markers_and_jacobian(trial)
            r_t = (pts[rows] - centre - obs)[ok].reshape(-1)
            cost_t = float(r_t @ r_t)
            if cost_t < cost:  # accept: less damping
                q, r, cost, lam = trial, r_t, cost_t, max(lam / 3, 1e-6)
                jac = jac_t.copy()
                if np.abs(step).max() < 1e-7:
                    break
            else:  # reject: more damping, same linearisation
                lam *= 10
                pts, jac = kin.markers_and_jacobian(q)
                if lam > 1e6:
                    break
        out[t] = q[6 : 6 + na]
        rms[t] = np.sqrt(cost / ok.sum()) if ok.any() else np.nan
    return out, rms


@dataclass(frozen=True)
class BundleResult:
    params: np.ndarray
    model: HandModel  # right-hand (canonical) model
    angles: np.ndarray  # (T, 23; 24 with the arch) per frame used
    residual_mm: np.ndarray  # (T, 20 + P) marker residual norms (NaN missing)
    iterations: int
    # each shared parameter's SD after the fit (marker noise MARKER_NOISE_MM, frames taken as independent, so
    # optimistic), from the last linearisation; set against a prior's SD it says whether the trial or the prior
    # decided the parameter
    param_sd: np.ndarray | None = None
    param_cov: np.ndarray | None = None  # their covariance (mm, rad), of which param_sd is the diagonal's root
    moves: np.ndarray | None = None  # marker_dependence of its packing: another fit of the same layout reuses it
    # whether it stopped because its cost stopped falling (by tol, or no step lowered it), not at its iteration
    # limit; and the share of its cost its last iteration took off
    converged: bool = True
    last_gain: float = 0.0


def marker_dependence(packing: Packing, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Which observed markers each shared parameter moves (P, 20 + P markers), found at a generic point: the
    parameters jittered and three random postures, so that no effect vanishes by coincidence (an arch axis
    moves nothing while the arch is straight). What moves a marker there moves it everywhere: the kinematic
    tree decides it."""
    rng = np.random.default_rng(0)  # fixed: a calibration is repeatable
    xg = x + rng.normal(0.0, 0.02, len(x))
    ag = rng.uniform(np.maximum(lo, -1.0), np.minimum(hi, 1.0), (3, len(lo)))
    base = _predict(packing.model(xg), ag)
    moves = np.empty((len(x), base.shape[1]), bool)
    for i in range(len(x)):
        dx = np.zeros(len(x))
        dx[i] = 1e-3
        moves[i] = np.abs(_predict(packing.model(xg + dx), ag) - base).max(axis=(0, 2)) > 0.0
    return moves


def _disjoint_groups(moves: np.ndarray, params: list[int]) -> list[list[int]]:
    """Parameters in groups whose members move no marker in common (greedy, most-connected first), so one
    forward difference per group gives every member's Jacobian column (Curtis, Powell and Reid 1974)."""
    groups: list[list[int]] = []
    taken: list[np.ndarray] = []
    for i in sorted(params, key=lambda i: -int(moves[i].sum())):
        for g, used in zip(groups, taken):
            if not (used & moves[i]).any():
                g.append(i)
                used |= moves[i]
                break
        else:
            groups.append([i])
            taken.append(moves[i].copy())
    return groups


def bundle_adjust(
    packing: Packing,
    observed: np.ndarray,
    angles0: np.ndarray,
    iterations: int = 25,
    huber_mm: float = 3.0,
    tol: float = 1e-6,
    moves: np.ndarray | None = None,
) -> BundleResult:
    """Levenberg-Marquardt over (shared parameters, per-frame angles) with a Schur complement. ``moves``: the
    ``marker_dependence`` of an earlier fit (``BundleResult.moves``) whose packing has the same layout."""
    x = packing.initial()
    ang = angles0.copy()
    vis = np.isfinite(observed).all(axis=2)  # (T, 20 + P)
    obs = np.where(vis[..., None], observed, 0.0)
    n_t, n_p = len(obs), len(x)
    rows = observed_rows(packing.template)
    n_r = 3 * len(rows)
    lam = 1e-2
    steps = np.full(n_p, 1e-4)
    lat = packing.lateral
    na = ang.shape[1]
    lo, hi = _LO[:na], _HI[:na]
    prior = np.zeros(n_p)  # quadratic prior weights (about zero), in the residuals' mm^2
    prior[lat] = (MARKER_NOISE_MM / PLACEMENT_SD_MM) ** 2 * np.asarray(packing.placement_weight or 1.0)
    dep = packing.depth
    prior[dep] = (MARKER_NOISE_MM / DEPTH_SD_MM) ** 2
    alo = packing.along
    # held as hard as the same marker's offset across the digit (a misfitting digit's harder, calibrate.placement_weights)
    weight = np.asarray(packing.placement_weight or np.ones(len(packing.digit_labels)))
    prior[alo] = (MARKER_NOISE_MM / ALONG_SD_MM) ** 2 * weight[packing.along_rows]
    walls = _walls(packing, n_p)
    prior[TILTS] = (MARKER_NOISE_MM / ABD_TILT_SD) ** 2
    arch_sd = np.array([ARCH_OBLIQUITY_SD, ARCH_RATIO_SD])[: 2 * packing.arch]
    prior[packing.arch_params] = (MARKER_NOISE_MM / arch_sd) ** 2
    prior[packing.wrist_offset_param] = (MARKER_NOISE_MM / WRIST_OFFSET_SD_MM) ** 2
    mean = np.zeros(n_p)  # the priors' centres: zero but for a held wrist centre's and a still finger's
    if packing.centre_prior_mm is not None:
        prior[0:3] = (MARKER_NOISE_MM / WRIST_PRIOR_SD_MM) ** 2
        mean[0:3] = packing.centre_prior_mm
    for i, value, sd in packing.held:
        prior[i] = (MARKER_NOISE_MM / sd) ** 2
        mean[i] = value

    def residuals(xv: np.ndarray, av: np.ndarray) -> np.ndarray:
        return (_predict(packing.model(xv), av) - obs) * vis[..., None]

    res = residuals(x, ang)
    if moves is None:  # else a fit of the same packing layout found it
        moves = marker_dependence(packing, x, lo, hi)
    groups = _disjoint_groups(moves, [i for i in range(n_p) if not lat.start <= i < alo.stop])
    # (block of parameters, [(marker row, parameter)]): parameters that each move their own markers alone
    own_rows = (
        (lat, [(k, lat.start + k) for k in range(lat.stop - lat.start)]),  # marker k's rows are 3k..3k+2
        (dep, [(k, dep.start + j) for k, j in enumerate(packing.depth_digit)]),
        (alo, [(row, alo.start + k) for k, row in enumerate(packing.along_rows)]),
    )
    done, converged, rel = 0, False, 0.0
    for it in range(1, iterations + 1):
        done = it
        model = packing.model(x)
        kin = HandKinematics(model)
        norms = np.linalg.norm(res, axis=2)
        w = np.where(norms > huber_mm, huber_mm / np.maximum(norms, 1e-12), 1.0) * vis  # (T, 20 + P)
        sw = np.sqrt(w)[..., None]
        # per-frame analytic Jacobians (T, 3 rows, 23)
        q = np.zeros((n_t, N_STATES))
        q[:, 6 : 6 + na] = ang
        jac = kin.markers_and_jacobians_many(q)[1]
        a = (jac[:, rows, :, 6 : 6 + na] * sw[:, :, :, None]).reshape(n_t, n_r, na)
        # shared-parameter Jacobian by forward differences (T, 3 rows, P); steps ~1e-4 mm or rad. Parameters that
        # move disjoint markers (one per digit, say) share an evaluation
        b = np.empty((n_t, n_r, n_p))
        for group in groups:
            dx = np.zeros(n_p)
            dx[group] = steps[group]
            diff = residuals(x + dx, ang) - res  # (T, 20 + P, 3)
            for i in group:
                b[:, :, i] = (np.where(moves[i][:, None], diff, 0.0) / steps[i] * sw).reshape(n_t, n_r)
        # parameters that each move their own markers alone share one evaluation per kind: each marker's offset
        # across its digit and along it moves that marker, a digit's depth moves that digit's markers
        for block, pairs in own_rows:
            dx = np.zeros(n_p)
            dx[block] = LATERAL_STEP_MM
            moved = (residuals(x + dx, ang) - res) / LATERAL_STEP_MM * sw  # (T, 20 + P, 3)
            b[:, :, block] = 0.0
            for row, i in pairs:
                b[:, 3 * row : 3 * row + 3, i] = moved[:, row]
        r = (res * sw).reshape(n_t, n_r)
        at = a.transpose(0, 2, 1)
        v = at @ a  # (T, 23, 23); batched products run on BLAS, einsum would not
        wm = b.transpose(0, 2, 1) @ a  # (T, P, 23)
        beyond = _overshoot(x, walls) != 0.0
        flat = b.reshape(-1, n_p)
        u = flat.T @ flat + np.diag(prior + WALL * beyond)
        ga = (at @ r[..., None])[..., 0]
        gb = flat.T @ r.reshape(-1) + prior * (x - mean) + WALL * _overshoot(x, walls)
        while True:
            vd = v + lam * (np.einsum("tii->ti", v)[:, :, None] * np.eye(na) + 1e-6 * np.eye(na))
            vinv_wt = np.linalg.solve(vd, wm.transpose(0, 2, 1))  # (T, 23, P)
            vinv_g = np.linalg.solve(vd, ga[..., None])[..., 0]  # (T, 23)
            schur = wm.transpose(1, 0, 2).reshape(n_p, -1) @ vinv_wt.reshape(-1, n_p)  # sum over frames
            s = u + lam * (np.diag(np.diag(u)) + 1e-6 * np.eye(n_p)) - schur
            rhs = gb - np.einsum("tpi,ti->p", wm, vinv_g)
            dx = -np.linalg.solve(s, rhs)
            da = -(vinv_g + np.einsum("tip,p->ti", vinv_wt, dx))
            da = np.clip(ang + da, lo, hi) - ang
            new_res = residuals(x + dx, ang + da)
            new_norms = np.linalg.norm(new_res, axis=2)
            new_cost = float(np.sum(w * new_norms**2) + _prior_cost(x + dx, prior, walls, mean))
            old_cost = float(np.sum(w * norms**2) + _prior_cost(x, prior, walls, mean))
            if new_cost < old_cost:
                x, ang, res = x + dx, ang + da, new_res
                lam = max(lam / 3, 1e-7)
                break
            lam *= 10
            if lam > 1e8:
                break
        rel = abs(old_cost - new_cost) / max(old_cost, 1e-12)
        if lam > 1e8 or rel < tol:
            converged = True
            break
    # the shared parameters' information, the frames' angles eliminated, undamped
    vinv_wt = np.linalg.solve(v + 1e-6 * np.eye(na), wm.transpose(0, 2, 1))
    info = u - wm.transpose(1, 0, 2).reshape(n_p, -1) @ vinv_wt.reshape(-1, n_p)
    try:
        inv = np.linalg.inv(info)
        param_sd = MARKER_NOISE_MM * np.sqrt(np.abs(np.diag(inv)))
        param_cov = MARKER_NOISE_MM**2 * inv
    except np.linalg.LinAlgError:
        param_cov = param_sd = None
    norms = np.linalg.norm(res, axis=2)
    norms[~vis] = np.nan
    return BundleResult(
        x, packing.model(x), ang, norms, done, param_sd, param_cov, moves, converged, 0.0 if lam > 1e8 else rel
    )
