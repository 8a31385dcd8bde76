"""The results store: one SQLite row per episode, written in transactions.

SQLite (the standard library's sqlite3) in WAL mode: every batch of episodes is one
transaction, so a run killed at any moment (SIGKILL included) loses at most the episodes
in flight and never leaves a half-written, duplicated or silently skipped episode. The
episode key (controller, d_front, speed, replicate) is the primary key: ``--resume``
runs exactly the missing keys.
"""

from __future__ import annotations

import csv
import json
import sqlite3
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

#: The columns of ``episodes``, in order: the key, the draws, then every metric.
KEY_COLUMNS: tuple[str, ...] = ("controller", "d_front", "speed", "replicate")
COLUMNS: tuple[tuple[str, str], ...] = (
    ("controller", "TEXT NOT NULL"),  # vehicle controller name
    ("d_front", "REAL NOT NULL"),  # d_front,0 [m]
    ("speed", "REAL NOT NULL"),  # initial and desired vehicle speed [m/s]
    ("replicate", "INTEGER NOT NULL"),  # 0..episodes-1
    ("seed", "INTEGER NOT NULL"),  # the experiment's seed
    ("gap_threshold", "REAL"),  # the pedestrian's tau_gap [s] (same across controllers)
    ("ped_desired_speed", "REAL"),  # the pedestrian's v0 [m/s] (same across controllers)
    ("error", "TEXT"),  # NULL, or the exception that failed the episode
    ("collided", "INTEGER"),  # 0/1
    ("min_distance", "REAL"),  # pedestrian centre to vehicle contour [m]
    ("mean_speed", "REAL"),  # [m/s]
    ("max_abs_accel", "REAL"),  # max |u| [m/s^2]
    ("min_vehicle_speed", "REAL"),  # [m/s]
    ("crossing_start_time", "REAL"),  # [s], NULL if it never crossed
    ("yielded", "TEXT"),  # who gave way: 'pedestrian', 'vehicle', 'collision' or 'none'
    ("first_through", "TEXT"),  # who left the conflict area first: 'pedestrian', 'vehicle'
    ("waiting_time", "REAL"),  # time the pedestrian spent waiting at the kerb [s]
    ("accepted_gap", "REAL"),  # t_gap when it started crossing [s], NULL if never
    ("crossing_duration", "REAL"),  # crossing start to finish [s], NULL if not finished
    ("post_encroachment_time", "REAL"),  # PET [s], NULL if the second user never entered
    ("mpc_infeasible_steps", "INTEGER"),  # MPC fallback steps (0 for other controllers)
    ("final_ped_state", "TEXT"),
    ("steps", "INTEGER"),
    ("duration", "REAL"),  # simulated time [s]
)
COLUMN_NAMES: tuple[str, ...] = tuple(name for name, _ in COLUMNS)

DATABASE = "results.sqlite"


def connect(directory: str | Path) -> sqlite3.Connection:
    """Open (creating if needed) the store of a run directory."""
    path = Path(directory)
    path.mkdir(parents=True, exist_ok=True)
    connection = sqlite3.connect(path / DATABASE)
    connection.execute("PRAGMA journal_mode=WAL")
    connection.execute("PRAGMA synchronous=NORMAL")
    columns = ", ".join(f"{name} {kind}" for name, kind in COLUMNS)
    key = ", ".join(KEY_COLUMNS)
    with connection:
        connection.execute(f"CREATE TABLE IF NOT EXISTS episodes ({columns}, PRIMARY KEY ({key}))")
        connection.execute("CREATE TABLE IF NOT EXISTS config (key TEXT PRIMARY KEY, value TEXT)")
    return connection


def save_config(connection: sqlite3.Connection, config: dict[str, Any]) -> None:
    """Store the run's configuration (JSON values)."""
    with connection:
        connection.executemany(
            "INSERT OR REPLACE INTO config (key, value) VALUES (?, ?)",
            [(key, json.dumps(value)) for key, value in config.items()],
        )


def load_config(connection: sqlite3.Connection) -> dict[str, Any]:
    """The run's configuration as stored by :func:`save_config`."""
    return {key: json.loads(value) for key, value in connection.execute("SELECT * FROM config")}


def done_keys(connection: sqlite3.Connection) -> set[tuple[str, float, float, int]]:
    """The keys of every stored episode (failed ones included)."""
    query = f"SELECT {', '.join(KEY_COLUMNS)} FROM episodes"
    return {(c, float(d), float(s), int(r)) for c, d, s, r in connection.execute(query)}


def delete_failed(connection: sqlite3.Connection) -> int:
    """Delete the episodes stored with an error (to run them again); how many."""
    with connection:
        return connection.execute("DELETE FROM episodes WHERE error IS NOT NULL").rowcount


def count_failed(connection: sqlite3.Connection) -> int:
    """Episodes stored with an error."""
    return int(
        connection.execute("SELECT COUNT(*) FROM episodes WHERE error IS NOT NULL").fetchone()[0]
    )


def write_rows(connection: sqlite3.Connection, rows: Sequence[dict[str, Any]]) -> None:
    """Insert a batch of episode rows in one transaction (missing columns are NULL)."""
    placeholders = ", ".join("?" for _ in COLUMN_NAMES)
    values = [tuple(row.get(name) for name in COLUMN_NAMES) for row in rows]
    with connection:
        connection.executemany(
            f"INSERT INTO episodes ({', '.join(COLUMN_NAMES)}) VALUES ({placeholders})", values
        )


def read_rows(connection: sqlite3.Connection) -> Iterator[dict[str, Any]]:
    """Every stored episode as a dict, in key order."""
    query = f"SELECT {', '.join(COLUMN_NAMES)} FROM episodes ORDER BY {', '.join(KEY_COLUMNS)}"
    for values in connection.execute(query):
        yield dict(zip(COLUMN_NAMES, values, strict=True))


def export_csv(rows: Iterable[dict[str, Any]], path: str | Path) -> None:
    """Write episode rows as CSV."""
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMN_NAMES)
        writer.writeheader()
        writer.writerows(rows)


def export_parquet(rows: Iterable[dict[str, Any]], path: str | Path) -> bool:
    """Write episode rows as Parquet if pyarrow is installed; whether it was written."""
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        return False
    table = pyarrow.Table.from_pylist(list(rows))
    pyarrow.parquet.write_table(table, path)
    return True
