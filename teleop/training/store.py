"""Training records in SQLite: trainees and their scored attempts.

One file (default ``<user data dir>/fracture-teleop/training.sqlite``, i.e.
``$XDG_DATA_HOME/fracture-teleop/`` on Linux), the standard library's
:mod:`sqlite3`. The schema is versioned with ``PRAGMA user_version``;
:data:`MIGRATIONS` upgrade an older file in place, each step in one
transaction. A file from a newer version is refused, never altered.

An attempt is written in one ``BEGIN IMMEDIATE`` transaction (the trainee row
if new, then the attempt): either all of it is stored or nothing. Any SQLite
failure — a corrupt file, a database locked by another writer past
``timeout_s``, a full disk — is raised as :class:`StoreError` (one line, exit
status 2); the caller keeps the attempt's recording and says where it is.
"""

from __future__ import annotations

import json
import math
import sqlite3
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from teleop.core.errors import UserError

__all__ = ["MIGRATIONS", "SCHEMA_VERSION", "AttemptRecord", "StoreError", "TrainingStore", "default_db_path"]


class StoreError(UserError):
    """The training database cannot be read or written (corrupt, locked, newer, unwritable)."""


def default_db_path() -> Path:
    """``<user data dir>/fracture-teleop/training.sqlite`` ($XDG_DATA_HOME on Linux)."""
    import platformdirs

    return Path(platformdirs.user_data_dir("fracture-teleop", appauthor=False)) / "training.sqlite"


def _v1(db: sqlite3.Connection) -> None:
    db.execute("""CREATE TABLE trainees (
        id INTEGER PRIMARY KEY,
        name TEXT NOT NULL UNIQUE,
        created_utc TEXT NOT NULL)""")
    db.execute("""CREATE TABLE attempts (
        id INTEGER PRIMARY KEY,
        trainee_id INTEGER NOT NULL REFERENCES trainees(id),
        scenario TEXT NOT NULL,
        started_utc TEXT NOT NULL,
        device TEXT NOT NULL,
        operator TEXT,
        seed INTEGER NOT NULL,
        score REAL NOT NULL CHECK (score BETWEEN 0 AND 100),
        components TEXT NOT NULL,
        recording TEXT NOT NULL)""")
    db.execute("CREATE INDEX attempts_by_trainee ON attempts(trainee_id, id)")


def _v2(db: sqlite3.Connection) -> None:
    # v2: how the score was computed, whether the host disturbed the attempt, the whole result
    db.execute("ALTER TABLE attempts ADD COLUMN scoring_version INTEGER NOT NULL DEFAULT 1")
    db.execute("ALTER TABLE attempts ADD COLUMN disturbed INTEGER NOT NULL DEFAULT 0")
    db.execute("ALTER TABLE attempts ADD COLUMN result TEXT")


#: migration i (1-based) takes the file from user_version i-1 to i
MIGRATIONS: tuple[Callable[[sqlite3.Connection], None], ...] = (_v1, _v2)
SCHEMA_VERSION = len(MIGRATIONS)


@dataclass(frozen=True, slots=True)
class AttemptRecord:
    """One stored attempt (``result``: the attempt's JSON object as printed)."""

    id: int
    trainee: str
    scenario: str
    started_utc: str
    device: str
    operator: str | None
    seed: int
    score: float
    components: dict[str, Any]
    recording: str
    scoring_version: int
    disturbed: bool
    result: dict[str, Any]

    def to_json_dict(self) -> dict[str, Any]:
        return {
            "attempt_id": self.id, "trainee": self.trainee, "scenario": self.scenario,
            "started_utc": self.started_utc, "device": self.device, "operator": self.operator, "seed": self.seed,
            "score": self.score, **{k: v.get("value") for k, v in self.components.items()},
            "components": self.components, "weakest": self.result.get("weakest"),
            "feedback": self.result.get("feedback"), "disturbed": self.disturbed, "recording": self.recording,
            "scoring_version": self.scoring_version,
        }


def _what(exc: sqlite3.Error) -> str:
    text = str(exc)
    if "locked" in text or "busy" in text:
        return f"{text} (another program is writing to it; try again when it has finished)"
    if isinstance(exc, sqlite3.DatabaseError) and ("not a database" in text or "malformed" in text):
        return f"{text} (the file is damaged; move it away to start a new one)"
    return text


class TrainingStore:
    """The training database (open with :meth:`open`; use as a context manager)."""

    def __init__(self, path: Path, db: sqlite3.Connection) -> None:
        self.path = path
        self._db = db

    @classmethod
    def open(cls, path: Path, timeout_s: float = 2.0, create: bool = True) -> TrainingStore:
        """Open (and create or upgrade) the database at ``path``; StoreError on any failure."""
        if not create and not path.exists():
            raise StoreError(f"training database {path}: no such file (no attempt recorded yet?)")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(f"training database {path}: cannot create its folder: {exc.strerror or exc}") from None
        try:
            # isolation_level=None: transactions are explicit (BEGIN IMMEDIATE … COMMIT)
            db = sqlite3.connect(path, timeout=timeout_s, isolation_level=None)
        except sqlite3.Error as exc:
            raise StoreError(f"training database {path}: {_what(exc)}") from None
        store = cls(path, db)
        try:
            db.execute("PRAGMA foreign_keys = ON")
            store._migrate()
        except sqlite3.Error as exc:
            db.close()
            raise StoreError(f"training database {path}: {_what(exc)}") from None
        except BaseException:
            db.close()
            raise
        return store

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> TrainingStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def schema_version(self) -> int:
        return int(self._db.execute("PRAGMA user_version").fetchone()[0])

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        db = self._db
        db.execute("BEGIN IMMEDIATE")  # take the write lock now: no half-done attempt under contention
        try:
            yield db
        except BaseException:
            db.execute("ROLLBACK")
            raise
        db.execute("COMMIT")

    def _migrate(self) -> None:
        version = self.schema_version
        if version > SCHEMA_VERSION:
            raise StoreError(f"training database {self.path}: schema version {version} is newer than this "
                             f"program's ({SCHEMA_VERSION}); upgrade fracture-teleop")
        if version == 0 and self._db.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]:
            raise StoreError(f"training database {self.path}: holds tables but no schema version: "
                             "not a fracture-teleop training file")
        for target in range(version + 1, SCHEMA_VERSION + 1):
            with self._transaction() as db:
                if int(db.execute("PRAGMA user_version").fetchone()[0]) >= target:
                    continue  # another process upgraded it meanwhile
                MIGRATIONS[target - 1](db)
                db.execute(f"PRAGMA user_version = {target:d}")

    # -- writing -------------------------------------------------------------
    def add_attempt(self, trainee: str, result: dict[str, Any], *, scenario: str, started_utc: str, device: str,
                    operator: str | None, seed: int, recording: str) -> int:
        """Store one scored attempt atomically; returns its id. ``result`` is the attempt's JSON object."""
        score = float(result["score"])
        if not (math.isfinite(score) and 0.0 <= score <= 100.0):
            raise StoreError(f"attempt score {score!r}: must be 0 … 100")
        try:
            with self._transaction() as db:
                db.execute("INSERT OR IGNORE INTO trainees(name, created_utc) VALUES (?, ?)", (trainee, started_utc))
                (tid,) = db.execute("SELECT id FROM trainees WHERE name = ?", (trainee,)).fetchone()
                cur = db.execute(
                    "INSERT INTO attempts(trainee_id, scenario, started_utc, device, operator, seed, score, "
                    "components, recording, scoring_version, disturbed, result) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (tid, scenario, started_utc, device, operator, int(seed), score,
                     json.dumps(result.get("components", {})), recording, int(result.get("scoring_version", 1)),
                     int(bool(result.get("disturbed", False))), json.dumps(result)),
                )
                return int(cur.lastrowid or 0)
        except sqlite3.Error as exc:
            raise StoreError(f"training database {self.path}: {_what(exc)}") from None

    # -- reading -------------------------------------------------------------
    def trainees(self) -> list[str]:
        return [r[0] for r in self._query("SELECT name FROM trainees ORDER BY name", ())]

    def attempts(self, trainee: str) -> list[AttemptRecord]:
        """The trainee's attempts, oldest first."""
        rows = self._query(
            "SELECT a.id, t.name, a.scenario, a.started_utc, a.device, a.operator, a.seed, a.score, a.components, "
            "a.recording, a.scoring_version, a.disturbed, a.result FROM attempts a JOIN trainees t "
            "ON a.trainee_id = t.id WHERE t.name = ? ORDER BY a.id", (trainee,))
        out = []
        for r in rows:
            try:
                components = json.loads(r[8])
                result = json.loads(r[12]) if r[12] else {}
            except ValueError as exc:
                raise StoreError(f"training database {self.path}: attempt {r[0]} is damaged ({exc})") from None
            out.append(AttemptRecord(int(r[0]), r[1], r[2], r[3], r[4], r[5], int(r[6]), float(r[7]), components,
                                     r[9], int(r[10]), bool(r[11]), result))
        return out

    def best_scores(self, trainee: str) -> dict[str, float]:
        """Best score per scenario of ``trainee``."""
        rows = self._query(
            "SELECT a.scenario, max(a.score) FROM attempts a JOIN trainees t ON a.trainee_id = t.id "
            "WHERE t.name = ? GROUP BY a.scenario", (trainee,))
        return {r[0]: float(r[1]) for r in rows}

    def _query(self, sql: str, params: tuple[Any, ...]) -> list[tuple[Any, ...]]:
        try:
            return list(self._db.execute(sql, params).fetchall())
        except sqlite3.Error as exc:
            raise StoreError(f"training database {self.path}: {_what(exc)}") from None
