"""The calibration quality report: numbers, a pass / warn / fail verdict each, and a hint.

Thresholds (documented here, shown in the report):

============================  =========  =========  ==============================================
check                         pass       warn       why
============================  =========  =========  ==============================================
digit plane fit RMS           <= 1.5 mm  <= 3 mm    markers off the digit's midline, or mislabelled
link length SD over frames    <= 3 mm    <= 5 mm    a loose or mislabelled marker (*)
link length for hand size     75-133 %   else warn  a marker off its joint along the digit (**)
model residual RMS per digit  <= 2 mm    <= 4 mm    the fitted model does not explain the markers
wrist centre fit residual     <= 2 mm    <= 4 mm    the hand was not rigid in the wrist-only part
wrist rotation, still fingers >= 30 deg  >= 15 deg  too little wrist motion to place its centre
flexion range per joint       >= 40 deg  >= 20 deg  a joint that hardly moved is poorly calibrated
abduction / thumb TM range    >= 10 deg  >= 5 deg   (TM: >= 20 / >= 10 deg)
marker visibility             >= 90 %    >= 70 %    a marker too often hidden
label order along each digit  >= 90 %    >= 75 %    of frames with MCP < PIP < DIP < TIP from the base
marker off the midline        <= 3 mm    else warn  the fitted offset across the digit (at most 4 mm)
finger axes' roll SD         <= 0.6 deg else warn  the trial barely tells the roll from abduction (***)
arch ratio CMC4 / CMC5        >= 0       else warn  CMC4 turning against CMC5 is no arch (with the arch)
============================  =========  =========  ==============================================

(*) per-frame lengths from the geometric method, whose base-joint estimate ignores that joint's
own half-angle tilt (up to ~2 mm SD on simulated data with full MCP flexion); the model itself is
refined by the bundle adjustment, so this spread measures marker stability, not model error.
(**) the fitted link against the nominal hand's scaled by the fingers' size; the distal link,
which ends at the nail marker, 60-150 % (``checks.LENGTH_BAND``, ``TIP_LENGTH_BAND``).
(***) the fit's own SD of each finger's flexion axes turned about its length; 0.6 deg is about 1 mm sideways at
a curled middle fingertip (``checks.ROLL_PASS_DEG``). A still finger's axes are held, so it has none.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

VERDICTS = ("pass", "warn", "fail")


@dataclass(frozen=True)
class Check:
    section: str  # digits | links | wrist | motion | visibility | labels | markers | model
    item: str  # e.g. "index", "index PIP-DIP", "I_TIP"
    value: float
    unit: str
    verdict: str
    hint: str = ""

    def line(self) -> str:
        mark = {"pass": "PASS", "warn": "WARN", "fail": "FAIL"}[self.verdict]
        text = f"  [{mark}] {self.item:<30} {self.value:8.2f} {self.unit:<3}"
        return text + (f"  - {self.hint}" if self.hint else "")


def grade(value: float, good: float, ok: float, higher_is_better: bool) -> str:
    if value != value:  # NaN: could not be measured
        return "fail"
    if higher_is_better:
        return "pass" if value >= good else "warn" if value >= ok else "fail"
    return "pass" if value <= good else "warn" if value <= ok else "fail"


@dataclass(frozen=True)
class QualityReport:
    checks: tuple[Check, ...]
    notes: tuple[str, ...] = ()

    @property
    def verdict(self) -> str:
        return max((c.verdict for c in self.checks), key=VERDICTS.index, default="pass")

    def failures(self) -> list[Check]:
        return [c for c in self.checks if c.verdict == "fail"]

    def to_dict(self) -> dict:
        return {"verdict": self.verdict, "checks": [asdict(c) for c in self.checks], "notes": list(self.notes)}

    @classmethod
    def from_dict(cls, d: dict) -> QualityReport:
        return cls(tuple(Check(**c) for c in d.get("checks", [])), tuple(d.get("notes", [])))

    def text(self) -> str:
        titles = {
            "subject": "Subject entries", "labels": "Marker labels", "visibility": "Marker visibility", "digits": "Digit plane fit",
            "links": "Link lengths (per-frame SD; model length for the hand's size)", "wrist": "Wrist centre", "motion": "Range of motion covered",
            "markers": "Markers off the digit's midline (fitted)", "along": "Joint markers off their joints along the digit (fitted)",
            "model": "Model fit",
        }  # fmt: skip
        out = [f"Calibration quality: {self.verdict.upper()}"]
        for sec, title in titles.items():
            rows = [c for c in self.checks if c.section == sec]
            if not rows:
                continue
            bad = [c for c in rows if c.verdict != "pass"]
            out.append(f"{title}: {len(rows) - len(bad)}/{len(rows)} pass")
            shown = rows if sec not in ("visibility", "labels") else bad
            out += [c.line() for c in shown]
        out += [f"Note: {n}" for n in self.notes]
        return "\n".join(out)


CARD_NAMES = ("root & wrist", "thumb", "index", "middle", "ring", "little")
_LABEL_DIGIT = {"T": "thumb", "I": "index", "M": "middle", "R": "ring", "L": "little"}
VERDICT_WORDS = {"pass": "good", "warn": "look at this", "fail": "redo"}


@dataclass(frozen=True)
class Card:
    """One part of the hand in the review: a traffic light, the sentence that matters, what to do."""

    name: str
    verdict: str
    sentence: str
    todo: str
    checks: tuple[Check, ...]


def card_of(check: Check) -> str:
    """Which card a check belongs to: a digit by its name or marker label, else root & wrist."""
    item = check.item
    for name in CARD_NAMES[1:]:
        if item.startswith(name):
            return name
    head = item.split("_")[0].split(" ")[0]
    return _LABEL_DIGIT.get(head, "root & wrist") if "_" in item or " " in item else "root & wrist"


def report_cards(report: QualityReport) -> list[Card]:
    """The report summarised per part of the hand, worst check first in each card's sentence."""
    cards = []
    for name in CARD_NAMES:
        checks = tuple(c for c in report.checks if card_of(c) == name)
        if not checks:
            continue
        worst = max(checks, key=lambda c: VERDICTS.index(c.verdict))
        bad = [c for c in checks if c.verdict != "pass"]
        if not bad:
            sentence, todo = f"all {len(checks)} checks pass", "nothing to do"
        else:
            shown = f"{worst.item}: {worst.value:.1f} {worst.unit}".strip()
            more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
            sentence = f"{shown}{more}"
            todo = worst.hint or (
                "record a trial that moves this part more" if worst.section == "motion" else "see details"
            )
        cards.append(Card(name, worst.verdict, sentence, todo, checks))
    return cards


def accepted_despite_failure(meta: dict, reason: str, via: str) -> dict:
    """The model's meta with a record that a failing calibration was accepted, why, and how (app or --force)."""
    import time

    reason = " ".join(reason.split())
    if not reason:
        raise ValueError("a failing calibration is accepted only with a reason")
    return meta | {"accepted_despite_fail": {"reason": reason, "via": via, "at": time.strftime("%Y-%m-%dT%H:%M:%S%z")}}


def acceptance_line(meta: dict) -> str | None:
    """The line the reports print for a model accepted despite a failing verdict (None otherwise)."""
    forced = meta.get("accepted_despite_fail") if isinstance(meta, dict) else None
    if not forced:
        return None
    return f"Accepted despite FAIL ({forced.get('via', '?')}, {forced.get('at', '?')}): {forced.get('reason', '')}"
