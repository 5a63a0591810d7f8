"""The path library of paper section 4.3: optimised segments kept across runs, looked up by eq. 3.

Every optimised trajectory segment is stored with the start state eq. 3 compares (start speed v,
length L, start slope θ) and its shape, so a new segment can start its optimisation from the
parameters of the most similar segment already simulated with the same car on the same road.
The store is one SQLite file that several runs may read and write at once: WAL journal mode
(readers never block the writer), a busy timeout, every write one ``BEGIN IMMEDIATE``
transaction, and one short-lived connection per operation (nothing held open between calls, so a
forked or spawned worker can use the same :class:`PathLibrary` object safely).

The start state and shape eq. 3 compares are defined in :mod:`segment_shape`.

Not here, but the caller's: the paper's repeated search at P_{N_p/k} when eq. 3 leaves several
candidates, and the check of the wheels' direction at a reflection point P_e.
"""
from __future__ import annotations

import itertools
import json
import math
import os
import sqlite3
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from stages.errors import InputError
from stages.simulate.segment_shape import DELTA_L, SHAPE_POINTS, Delta, SegmentShape, frozen_shape, eq3_mask, shape_distance_m

SCHEMA_VERSION = 1
"""PRAGMA user_version of a library this code reads and writes."""
APPLICATION_ID = 0x52454E41
"""PRAGMA application_id ("RENA"): marks the SQLite file as a reenact path library."""
BUSY_TIMEOUT_S = 30.0
"""How long a write waits for another run's transaction before giving up."""
PRUNE_DELTA = 0.97
PRUNE_TOLERANCE_M = 0.05
DEFAULT_CANDIDATES = 8
ENV_PATH = "REENACT_LIBRARY"

_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value INTEGER NOT NULL);
CREATE TABLE segments (
    id INTEGER PRIMARY KEY,
    vehicle_key TEXT NOT NULL,
    start_speed_m_s REAL NOT NULL,
    length_m REAL NOT NULL,
    start_slope_rad REAL NOT NULL,
    duration_s REAL NOT NULL,
    end_speed_m_s REAL NOT NULL,
    shape_points INTEGER NOT NULL,
    shape_xy_m BLOB NOT NULL,
    params_json TEXT NOT NULL,
    similarity REAL NOT NULL,
    created_utc TEXT NOT NULL,
    hits INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX segments_eq3 ON segments (vehicle_key, start_speed_m_s, length_m);
INSERT INTO meta (key, value) VALUES ('revision', 0);
"""
_COLUMNS = (
    "id, vehicle_key, start_speed_m_s, length_m, start_slope_rad, duration_s, end_speed_m_s,"
    " shape_xy_m, params_json, similarity, hits, created_utc"
)


@dataclass(frozen=True, eq=False)
class LibraryEntry:
    """A stored segment: its shape, the optimiser's parameters that made it (opaque JSON), the
    similarity they reached, and how often it was a new segment's starting point."""

    id: int
    vehicle_key: str
    shape: SegmentShape
    params: dict
    similarity: float
    hits: int
    created_utc: str


def _start_states(shapes: list[SegmentShape]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    states = np.array([(s.start_speed_m_s, s.length_m, s.start_slope_rad) for s in shapes], dtype=float)
    return tuple(states.reshape(-1, 3).T)


def _range(value: float, delta: float) -> tuple[float, float]:
    """Values whose min/max ratio with ``value`` reaches delta: [δ value, value / δ], widened by
    a hair so float rounding at the edge never hides a row the exact test would let through."""
    return value * delta * (1 - 1e-9), value / delta * (1 + 1e-9)


# -- the store --------------------------------------------------------------------------------
def default_library_path() -> Path:
    """$REENACT_LIBRARY, else $XDG_CACHE_HOME/reenact/path_library.sqlite, else the same under
    ~/.cache (the XDG default; a relative XDG_CACHE_HOME is ignored, as the spec says)."""
    explicit = os.environ.get(ENV_PATH, "").strip()
    if explicit:
        return Path(explicit).expanduser()
    cache = os.environ.get("XDG_CACHE_HOME", "").strip()
    root = Path(cache) if cache and Path(cache).is_absolute() else Path.home() / ".cache"
    return root / "reenact" / "path_library.sqlite"


class PathLibrary:
    """Optimised segments in one SQLite file, shared by every run that uses the same file."""

    def __init__(self, path: str | Path):
        """Open the library at ``path``, creating the file and its schema if absent; a file that
        is not a path library (not SQLite, another schema or version) is an InputError."""
        self.path = Path(path)
        if self.path.is_dir():
            raise InputError(self.path, "is a folder, not a path library file")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._connection() as db:
            self._check_or_create(db)

    # connections and transactions
    @contextmanager
    def _connection(self) -> Iterator[sqlite3.Connection]:
        """A short-lived connection; SQLite's failures become one line naming the file."""
        try:
            db = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_S, isolation_level=None)
        except sqlite3.Error as exc:
            raise InputError(self.path, f"cannot open the path library: {exc}") from exc
        try:
            # a cache: losing the last commits on power loss is harmless, an fsync per commit is not
            db.execute("PRAGMA synchronous = NORMAL")
            yield db
        except sqlite3.DatabaseError as exc:
            raise InputError(self.path, _problem(exc)) from exc
        finally:
            db.close()

    @contextmanager
    def _write(self, new_revision: bool = True) -> Iterator[sqlite3.Connection]:
        """One write transaction, taken before the first read so it never has to upgrade a read
        lock (in WAL mode an upgrade that meets another writer fails at once, past the timeout);
        it counts one revision unless it changes only a use count."""
        with self._connection() as db:
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
                if new_revision:
                    db.execute("UPDATE meta SET value = value + 1 WHERE key = 'revision'")
                db.execute("COMMIT")
            except BaseException:
                if db.in_transaction:
                    db.execute("ROLLBACK")
                raise

    def _check_or_create(self, db: sqlite3.Connection) -> None:
        version, app_id = _versions(db)  # a file that is not SQLite fails here
        if version == 0 and app_id == 0:
            # WAL is a property of the file: set once, before the schema, outside a transaction
            db.execute("PRAGMA journal_mode = WAL")
            db.execute("BEGIN IMMEDIATE")
            version, app_id = _versions(db)  # another run may have created it meanwhile
            if version == 0 and app_id == 0 and not _has_tables(db):
                for statement in _SCHEMA.strip().split(";\n"):
                    db.execute(statement)
                # the header pragmas are transactional: a half-made library is never seen
                db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
                db.execute("COMMIT")
                return
            db.execute("ROLLBACK")
        self._check_schema(version, app_id, db)

    def _check_schema(self, version: int, app_id: int, db: sqlite3.Connection) -> None:
        if app_id != APPLICATION_ID:
            raise InputError(self.path, "not a path library: an SQLite database of another program")
        if version != SCHEMA_VERSION:
            raise InputError(
                self.path, f"path library schema version {version}, this reenact reads version {SCHEMA_VERSION}"
            )
        if not {"meta", "segments"} <= _table_names(db):
            raise InputError(self.path, "not a path library: its tables are missing")

    # reads
    @property
    def revision(self) -> int:
        """The count of write transactions so far: (path, revision) names what a run looked up."""
        with self._connection() as db:
            return _revision(db)

    def candidates(
        self, vehicle_key: str, shape: SegmentShape, delta_l: Delta = DELTA_L, limit: int = DEFAULT_CANDIDATES
    ) -> list[LibraryEntry]:
        """Eq. 3: the entries of ``vehicle_key`` whose start speed, length and start slope ratios
        with ``shape`` reach δ_L1..3, the nearest shape first (then the higher similarity).

        The speed and length tests are a range query on the index (vehicle_key, v, L); the slope
        test and the exact ratios are checked on what it returns."""
        speed_range, length_range = _range(shape.start_speed_m_s, delta_l[0]), _range(shape.length_m, delta_l[1])
        with self._connection() as db:
            rows = db.execute(
                f"SELECT {_COLUMNS} FROM segments WHERE vehicle_key = ?"
                " AND start_speed_m_s BETWEEN ? AND ? AND length_m BETWEEN ? AND ?",
                (vehicle_key, *speed_range, *length_range),
            ).fetchall()
        entries = [_entry(row) for row in rows]
        passing = eq3_mask(shape, *_start_states([e.shape for e in entries]), delta_l)
        entries = [entry for entry, ok in zip(entries, passing) if ok]
        entries.sort(key=lambda e: (shape_distance_m(shape, e.shape), -e.similarity, e.id))
        return entries[:limit]

    def stats(self) -> dict:
        """Entries, vehicle keys, hits and the file's size, for ``reenact library stats``."""
        with self._connection() as db:
            entries, keys, hits, entries_hit = db.execute(
                "SELECT COUNT(*), COUNT(DISTINCT vehicle_key), COALESCE(SUM(hits), 0),"
                " COUNT(CASE WHEN hits > 0 THEN 1 END) FROM segments"
            ).fetchone()
            revision = _revision(db)
        return {
            "path": str(self.path),
            "entries": int(entries),
            "vehicle_keys": int(keys),
            "hits_total": int(hits),
            "entries_hit": int(entries_hit),
            "revision": revision,
            "file_size_bytes": self.path.stat().st_size,
            "schema_version": SCHEMA_VERSION,
        }

    # writes: each one transaction, each one revision
    def add(self, vehicle_key: str, shape: SegmentShape, params: dict, similarity: float) -> int:
        """Store an optimised segment: its shape, the optimiser's parameters that produced it
        (JSON, opaque here) and the similarity they reached. Returns the new entry's id."""
        row = _row(vehicle_key, shape, params, similarity)
        with self._write() as db:
            cursor = db.execute(
                "INSERT INTO segments (vehicle_key, start_speed_m_s, length_m, start_slope_rad, duration_s,"
                " end_speed_m_s, shape_points, shape_xy_m, params_json, similarity, created_utc)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                row,
            )
            return int(cursor.lastrowid)

    def record_hit(self, entry_id: int) -> None:
        """Count one use of an entry as a starting point. An entry another run pruned meanwhile
        is no error: the hit is simply not counted. A use changes no entry, so no revision: a run
        whose every segment is a hit leaves the library as it found it."""
        with self._write(new_revision=False) as db:
            db.execute("UPDATE segments SET hits = hits + 1 WHERE id = ?", (int(entry_id),))

    def prune(self, shape_tolerance_m: float = PRUNE_TOLERANCE_M, delta: float = PRUNE_DELTA) -> int:
        """Remove near-duplicates: entries of one vehicle key whose eq. 3 ratios all reach the
        strict ``delta`` and whose shapes are within ``shape_tolerance_m`` (RMS) of an entry
        kept. The best are kept: higher similarity, then more hits, then the older. Returns how
        many were removed."""
        with self._write() as db:
            rows = db.execute(f"SELECT {_COLUMNS} FROM segments ORDER BY vehicle_key").fetchall()
            doomed = _near_duplicates([_entry(r) for r in rows], shape_tolerance_m, (delta,) * 3)
            db.executemany("DELETE FROM segments WHERE id = ?", [(i,) for i in doomed])
        return len(doomed)

    def clear(self) -> int:
        """Remove every entry; returns how many there were."""
        with self._write() as db:
            return db.execute("DELETE FROM segments").rowcount


def _problem(exc: sqlite3.DatabaseError) -> str:
    if getattr(exc, "sqlite_errorname", "") in ("SQLITE_BUSY", "SQLITE_LOCKED"):
        return f"path library busy: another run held it longer than {BUSY_TIMEOUT_S:.0f} s ({exc})"
    return f"not a usable path library: {exc}"


# -- rows -------------------------------------------------------------------------------------
def _versions(db: sqlite3.Connection) -> tuple[int, int]:
    version = db.execute("PRAGMA user_version").fetchone()[0]
    return int(version), int(db.execute("PRAGMA application_id").fetchone()[0])


def _revision(db: sqlite3.Connection) -> int:
    return int(db.execute("SELECT value FROM meta WHERE key = 'revision'").fetchone()[0])


def _table_names(db: sqlite3.Connection) -> set[str]:
    return {name for (name,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}


def _has_tables(db: sqlite3.Connection) -> bool:
    return bool(_table_names(db))


def _row(vehicle_key: str, shape: SegmentShape, params: dict, similarity: float) -> tuple:
    """The values of an INSERT; refuses what would make the entry unreadable or unmatchable."""
    points = np.asarray(shape.points_xy_m, dtype="<f4")
    numbers = (shape.start_speed_m_s, shape.length_m, shape.start_slope_rad, shape.duration_s, shape.end_speed_m_s)
    if not (points.shape == (SHAPE_POINTS, 2) and np.isfinite(points).all()):
        raise ValueError(f"a shape's points must be a finite ({SHAPE_POINTS}, 2) array, as shape_of makes")
    if not all(math.isfinite(n) for n in (*numbers, similarity)):
        raise ValueError("a library entry's numbers must be finite")
    params_json = json.dumps(params, sort_keys=True, allow_nan=False)
    created_utc = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    shape_values = (*map(float, numbers), len(points), points.tobytes())
    return (str(vehicle_key), *shape_values, params_json, float(similarity), created_utc)


def _entry(row: tuple) -> LibraryEntry:
    (entry_id, key, speed, length, slope, duration, end_speed, blob, params_json, similarity, hits, created) = row
    shape = frozen_shape(
        points_xy_m=np.frombuffer(blob, dtype="<f4").reshape(-1, 2),
        start_speed_m_s=speed,
        length_m=length,
        start_slope_rad=slope,
        duration_s=duration,
        end_speed_m_s=end_speed,
    )
    return LibraryEntry(entry_id, key, shape, json.loads(params_json), similarity, hits, created)


def _near_duplicates(entries: list[LibraryEntry], tolerance_m: float, delta_l: Delta) -> list[int]:
    """Ids of the entries within reach of a better one of the same key."""
    ranked = sorted(entries, key=lambda e: (e.vehicle_key, -e.similarity, -e.hits, e.id))
    doomed = []
    for _, group in itertools.groupby(ranked, key=lambda e: e.vehicle_key):
        doomed += _duplicates_in(list(group), tolerance_m, delta_l)
    return doomed


def _duplicates_in(ranked: list[LibraryEntry], tolerance_m: float, delta_l: Delta) -> list[int]:
    """A greedy pass, best first, against the entries kept so far (not against those removed:
    a chain of small differences must not remove its far end)."""
    shapes = [e.shape for e in ranked]
    speeds, lengths, slopes = _start_states(shapes)
    points = np.stack([s.points_xy_m for s in shapes])
    kept, doomed = np.zeros(len(ranked), dtype=bool), []
    for i, entry in enumerate(ranked):
        earlier = np.flatnonzero(kept)
        near = earlier[eq3_mask(entry.shape, speeds[earlier], lengths[earlier], slopes[earlier], delta_l)]
        rms_m = np.sqrt(np.mean(np.sum((points[near] - points[i]) ** 2, axis=2), axis=1))
        if near.size and rms_m.min() < tolerance_m:
            doomed.append(entry.id)
        else:
            kept[i] = True
    return doomed
