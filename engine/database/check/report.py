"""What a check reports: its findings, each a problem or a note, and what a repair did."""

from __future__ import annotations

from dataclasses import dataclass, field

PROBLEM = "problem"
NOTE = "note"


@dataclass(frozen=True)
class Finding:
    """One thing the check found: its severity, kind, a one-line message, and what it is about."""

    severity: str
    kind: str
    message: str
    motion_id: int | None = None
    path: str | None = None

    def to_dict(self) -> dict:
        return {"severity": self.severity, "kind": self.kind, "message": self.message,
                "motion_id": self.motion_id, "path": self.path}


@dataclass
class CheckReport:
    """What :func:`check_database` found, what a repair did, and what is still wrong."""

    path: str
    system: str = "SQLite"
    """The database system checked ("SQLite", "PostgreSQL")."""
    motions: int = 0
    codewords: int = 0
    generation: int | None = None
    integrity: list[str] = field(default_factory=list)
    findings: list[Finding] = field(default_factory=list)
    actions: list[str] = field(default_factory=list)
    remaining: list[Finding] = field(default_factory=list)
    repaired: bool = False
    dry_run: bool = False
    backup: str | None = None           # the copy a repair wrote before deleting anything
    database_changed: bool = False      # the repair wrote (or, in a dry run, would write) to the database

    @property
    def problems(self) -> list[Finding]:
        """Problems still present (after the repair, when one ran)."""
        return [f for f in self.remaining if f.severity == PROBLEM]

    @property
    def healthy(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict:
        return {"path": self.path, "healthy": self.healthy, "repaired": self.repaired, "dry_run": self.dry_run,
                "backup": self.backup, "motions": self.motions,
                "codewords": self.codewords, "generation": self.generation, "integrity": self.integrity,
                "findings": [f.to_dict() for f in self.findings], "actions": list(self.actions),
                "remaining": [f.to_dict() for f in self.remaining]}
