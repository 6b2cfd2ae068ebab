"""A session folder on disk: the subject file, trials, the calibrated model and results."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from handtrack.calibration.subject import Subject, SubjectError
from handtrack.io.trial import TRIAL_SUFFIXES
from handtrack.io.unfinished import is_recovered


@dataclass(frozen=True)
class SessionFolder:
    """What a session folder holds (read-only view; nothing is loaded eagerly but the subject)."""

    path: Path
    subject: Subject | None
    subject_error: str | None
    trials: tuple[Path, ...]
    model_path: Path | None
    recovered: tuple[Path, ...] = ()  # recordings and row files saved from runs that were cut short

    @property
    def name(self) -> str:
        """The subject ID when there is a valid subject file, else the folder name."""
        return self.subject.subject if self.subject else self.path.name

    @classmethod
    def open(cls, path: str | Path) -> SessionFolder:
        path = Path(path).resolve()
        if not path.is_dir():
            raise ValueError(f"{path}: session folder not found")
        subject, err = None, None
        sj = path / "subject.json"
        if sj.exists():
            try:
                subject = Subject.load(sj)
            except SubjectError as exc:
                err = str(exc)
        trials = tuple(
            sorted(
                p
                for p in path.iterdir()
                if p.suffix.lower() in TRIAL_SUFFIXES
                and p.is_file()
                and not (is_recovered(p) and p.suffix.lower() == ".csv")  # a cut-short run's angle rows
            )
        )
        model = path / "MODEL.json"
        recovered = tuple(
            sorted(p for d in (path, path / "live") if d.is_dir() for p in d.iterdir() if is_recovered(p))
        )
        return cls(path, subject, err, trials, model if model.exists() else None, recovered)


@dataclass
class SessionState:
    """What the app remembers about a session (``session.json`` in the folder, autosaved)."""

    operator: str = ""
    notes: str = ""
    step: str = "subject"
    calibration_trials: list[str] | None = None
    tracked: list[str] | None = None
    label_map: str | None = None  # path of the label map JSON for this session's marker set
    tracker_options: dict | None = None  # TrackerOptions.to_dict(): offline and live tracking use the same

    @classmethod
    def load(cls, folder: str | Path) -> SessionState:
        import json

        path = Path(folder) / "session.json"
        if not path.exists():
            return cls()
        try:
            d = json.loads(path.read_text())
        except json.JSONDecodeError:
            return cls(notes=f"(session.json was unreadable and has been reset: {path})")
        keys = ("operator", "notes", "step", "calibration_trials", "tracked", "label_map", "tracker_options")
        known = {k: d[k] for k in keys if k in d}
        return cls(**known)

    def save(self, folder: str | Path) -> None:
        import json
        from dataclasses import asdict

        from handtrack.disk.atomic import atomic_path

        # saved on every edit: atomic (a kill leaves the old or the new file), not synced each time
        with atomic_path(Path(folder) / "session.json", durable=False) as tmp:
            tmp.write_text(json.dumps(asdict(self), indent=2))
