"""The grasp database's SQLite schema, its migrations and its connections.

:data:`SCHEMA` is the tables of a grasp database (runs, hands, objects,
tasks, grasps, failures); :func:`connect_for_build` opens or creates one
for writing (WAL, full sync, foreign keys) and adds the columns of later
versions to an older file; :func:`connect_existing` opens one for reading,
refusing a file that is not a grasp database with :class:`DatabaseError`.
"""

from __future__ import annotations

import os
import sqlite3
from pathlib import Path

from .errors import InputError

__all__ = ["SCHEMA", "SCHEMA_VERSION", "QUALITY_COLUMNS", "DatabaseError", "connect_existing", "connect_for_build",
           "columns"]

#: Quality columns of the ``grasps`` table (every quality is also in ``qualities`` JSON).
QUALITY_COLUMNS = ("qm_bf", "qm_bf_hull", "inscribed_ball", "inscribed_ball_torque_scaled", "epsilon_l1")
SCHEMA_VERSION = 1

SCHEMA = f"""
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS hands (
    id INTEGER PRIMARY KEY, name TEXT NOT NULL, description_sha256 TEXT NOT NULL,
    UNIQUE (name, description_sha256));
CREATE TABLE IF NOT EXISTS runs (
    id INTEGER PRIMARY KEY, hand_id INTEGER NOT NULL REFERENCES hands(id), parameters TEXT NOT NULL,
    version TEXT NOT NULL, seed INTEGER NOT NULL, created REAL NOT NULL);
CREATE TABLE IF NOT EXISTS objects (
    id INTEGER PRIMARY KEY, path TEXT NOT NULL, sha256 TEXT NOT NULL, scale REAL NOT NULL,
    name TEXT NOT NULL, mass REAL, volume REAL, center_of_mass TEXT, inertia TEXT, extents TEXT, mu REAL,
    UNIQUE (path, sha256, scale));
CREATE TABLE IF NOT EXISTS tasks (
    run_id INTEGER NOT NULL REFERENCES runs(id), path TEXT NOT NULL, sha256 TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('done', 'failed')), object_id INTEGER REFERENCES objects(id),
    seed INTEGER NOT NULL, n_grasps INTEGER NOT NULL, evaluated INTEGER, valid INTEGER,
    plan_seconds REAL, message TEXT, PRIMARY KEY (run_id, path, sha256));
CREATE TABLE IF NOT EXISTS grasps (
    id INTEGER PRIMARY KEY, object_id INTEGER NOT NULL REFERENCES objects(id),
    run_id INTEGER NOT NULL REFERENCES runs(id), rank INTEGER NOT NULL,
    pose TEXT NOT NULL, joint_values TEXT NOT NULL, contacts TEXT NOT NULL, qualities TEXT NOT NULL,
    {", ".join(f"{c} REAL" for c in QUALITY_COLUMNS)},
    force_closure INTEGER NOT NULL, preshape TEXT NOT NULL, stats TEXT NOT NULL, execution TEXT,
    simulation TEXT, held INTEGER, tws TEXT, held_share REAL,
    stable_pose INTEGER, stable_probability REAL, world TEXT,
    UNIQUE (run_id, object_id, rank));
CREATE INDEX IF NOT EXISTS grasps_qm_bf ON grasps (qm_bf);
CREATE INDEX IF NOT EXISTS grasps_object ON grasps (object_id, run_id);
CREATE TABLE IF NOT EXISTS failures (
    id INTEGER PRIMARY KEY, run_id INTEGER NOT NULL REFERENCES runs(id), path TEXT NOT NULL,
    sha256 TEXT NOT NULL, message TEXT NOT NULL);
"""


class DatabaseError(InputError):
    """A grasp database is missing, not a database, or built with other parameters."""


def connect_existing(path: str | os.PathLike, readonly: bool = True) -> sqlite3.Connection:
    p = Path(path)
    if not p.is_file():
        raise DatabaseError(f"{path}: no such grasp database (build one with 'handplanner db build')")
    try:
        uri = f"{p.resolve().as_uri()}?mode={'ro' if readonly else 'rw'}"
        con = sqlite3.connect(uri, uri=True, timeout=60.0)
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    except sqlite3.DatabaseError as exc:
        raise DatabaseError(f"{path}: not an SQLite database ({exc})") from None
    if not {"runs", "grasps", "objects", "tasks"} <= tables:
        con.close()
        raise DatabaseError(f"{path}: an SQLite database but not a handplanner grasp database "
                            f"(tables: {', '.join(sorted(tables)) or 'none'})")
    return con


def connect_for_build(path: str | os.PathLike) -> sqlite3.Connection:
    p = Path(path)
    if p.exists():
        con = connect_existing(p, readonly=False)
    else:
        if not p.parent.is_dir():
            raise DatabaseError(f"{path}: the directory {p.parent} does not exist")
        con = sqlite3.connect(str(p), timeout=60.0)
    con.isolation_level = None  # explicit BEGIN/COMMIT
    con.execute("PRAGMA journal_mode=WAL")
    con.execute("PRAGMA synchronous=FULL")
    con.execute("PRAGMA foreign_keys=ON")
    con.executescript(SCHEMA)
    cols = columns(con, "grasps")
    if "execution" not in cols:  # a database from before grasps were executable
        con.execute("ALTER TABLE grasps ADD COLUMN execution TEXT")
    if "simulation" not in cols:  # ... or simulated
        con.execute("ALTER TABLE grasps ADD COLUMN simulation TEXT")
        con.execute("ALTER TABLE grasps ADD COLUMN held INTEGER")
    if "tws" not in cols:  # ... or ranked by a task wrench space
        con.execute("ALTER TABLE grasps ADD COLUMN tws TEXT")
    if "held_share" not in cols:  # ... or simulated with noise trials
        con.execute("ALTER TABLE grasps ADD COLUMN held_share REAL")
    if "world" not in cols:  # ... or planned on a table
        con.execute("ALTER TABLE grasps ADD COLUMN stable_pose INTEGER")
        con.execute("ALTER TABLE grasps ADD COLUMN stable_probability REAL")
        con.execute("ALTER TABLE grasps ADD COLUMN world TEXT")
    con.execute("INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
    return con


def columns(con: sqlite3.Connection, table: str) -> set[str]:
    return {r[1] for r in con.execute(f"PRAGMA table_info({table})")}
