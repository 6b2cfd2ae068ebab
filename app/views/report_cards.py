"""The calibration review, summary first: one card per part of the hand with a traffic light,
the sentence that matters and what to do (``core.calibration.quality.report_cards``)."""

from __future__ import annotations

from PySide6.QtWidgets import QFrame, QGridLayout, QLabel, QVBoxLayout, QWidget

from handtrack.calibration.quality import VERDICT_WORDS, QualityReport, report_cards

LIGHT = {"pass": "#2e7d32", "warn": "#ef6c00", "fail": "#c62828"}
BACKGROUND = {"pass": "#eef7ee", "warn": "#fff6e5", "fail": "#fdecec"}


class CardWidget(QFrame):
    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.setFrameShape(QFrame.Shape.StyledPanel)
        box = QVBoxLayout(self)
        self.title = QLabel()
        self.sentence = QLabel()
        self.todo = QLabel()
        for w in (self.sentence, self.todo):
            w.setWordWrap(True)
        box.addWidget(self.title)
        box.addWidget(self.sentence)
        box.addWidget(self.todo)
        box.addStretch(1)

    def show_card(self, card) -> None:
        colour = LIGHT[card.verdict]
        self.title.setText(
            f"<span style='color:{colour}; font-size:18pt'>●</span> "
            f"<b style='font-size:12pt'>{card.name.capitalize()}</b> — {VERDICT_WORDS[card.verdict]}"
        )
        self.sentence.setText(card.sentence)
        self.todo.setText(f"<i>What to do:</i> {card.todo}")
        self.setStyleSheet(f"CardWidget {{ background: {BACKGROUND[card.verdict]}; border: 1px solid {colour}; }}")
        self.setToolTip("\n".join(c.line().strip() for c in card.checks))


class ReportCardsWidget(QWidget):
    """Up to six cards (root & wrist, thumb, index, middle, ring, little) in two rows."""

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self.grid = QGridLayout(self)
        self.grid.setContentsMargins(0, 0, 0, 0)
        self.grid.setRowStretch(2, 1)  # the cards keep their height; the space is left below them
        self.cards: list[CardWidget] = []
        self.shown: list = []

    def set_report(self, report: QualityReport) -> None:
        self.shown = report_cards(report)
        while len(self.cards) < len(self.shown):
            card = CardWidget()
            self.grid.addWidget(card, len(self.cards) // 3, len(self.cards) % 3)
            self.cards.append(card)
        for k, w in enumerate(self.cards):
            w.setVisible(k < len(self.shown))
            if k < len(self.shown):
                w.show_card(self.shown[k])
