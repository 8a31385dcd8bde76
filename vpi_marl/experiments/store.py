"""The results store: one SQLite row per episode, written in transactions.

SQLite (the standard library's sqlite3) in WAL mode: every batch of episodes is one
transaction, so a run killed at any moment (SIGKILL included) loses at most the episodes
in flight and never leaves a half-written, duplicated or silently skipped episode. The
episode key (condition, d_front, speed, replicate) is the primary key: ``--resume``
runs exactly the missing keys. Every metric a layer reports that is not a fixed column
is kept, as JSON, in the ``extra`` column. A crowd episode's road users are rows of a
second table, ``agents`` (:data:`AGENT_COLUMNS`), written in the episode's transaction.

Stores written by vpi_marl 0.1.0 (their key column is ``controller``) are read as they
are: :func:`read_rows` names that column ``condition`` and gives them no ``extra``.
Nothing is added to them (:func:`connect` refuses); they are opened read-only.
"""

from __future__ import annotations

import csv
import json
import math
import sqlite3
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: The columns of ``episodes``, in order: the key, the draws, every fixed metric, extra.
KEY_COLUMNS: tuple[str, ...] = ("condition", "d_front", "speed", "replicate")
COLUMNS: tuple[tuple[str, str], ...] = (
    ("condition", "TEXT NOT NULL"),  # the condition's name
    ("d_front", "REAL NOT NULL"),  # d_front,0 [m]
    ("speed", "REAL NOT NULL"),  # initial and desired vehicle speed [m/s]
    ("replicate", "INTEGER NOT NULL"),  # 0..episodes-1
    ("seed", "INTEGER NOT NULL"),  # the experiment's seed
    ("gap_threshold", "REAL"),  # the pedestrian's tau_gap [s] (same across conditions)
    ("ped_desired_speed", "REAL"),  # the pedestrian's v0 [m/s] (same across conditions)
    ("error", "TEXT"),  # NULL, or the exception that failed the episode
    ("collided", "INTEGER"),  # 0/1
    ("min_distance", "REAL"),  # pedestrian centre to vehicle contour [m]
    ("mean_speed", "REAL"),  # [m/s]
    ("efficiency", "REAL"),  # mean of min(v, v_0,veh) / v_0,veh over the steps
    ("time_over_speed", "REAL"),  # time more than 0.1 m/s above v_0,veh [s]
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
    ("final_ped_state", "TEXT"),  # the pedestrian's phase at the end
    ("steps", "INTEGER"),
    ("duration", "REAL"),  # simulated time [s]
    ("extra", "TEXT"),  # JSON: the layers' other metrics ({name: value}); NULL if none
)
COLUMN_NAMES: tuple[str, ...] = tuple(name for name, _ in COLUMNS)
#: The columns of ``agents``: one row per road user of a crowd episode (one-on-one
#: episodes have none), keyed by the episode's key and the agent's name. NULL where a
#: metric is not the role's or not defined (see docs/crowds.md's metrics).
AGENT_COLUMNS: tuple[tuple[str, str], ...] = (
    *COLUMNS[: len(KEY_COLUMNS)],
    ("agent", "TEXT NOT NULL"),  # pedestrian_i or vehicle_j
    ("role", "TEXT NOT NULL"),  # 'pedestrian' or 'vehicle'
    ("lane", "INTEGER"),  # a vehicle's lane, 0 at the near kerb
    ("layer", "TEXT"),  # the road user's interaction layer ('learned': its actions)
    ("from_far_side", "INTEGER"),  # 0/1: a pedestrian from the far kerb
    ("spawn_time", "REAL"),  # a pedestrian's drawn spawn time [s]
    ("appearance_time", "REAL"),  # when it appeared (later if its slot was taken) [s]
    ("desired_speed", "REAL"),  # v0 of a pedestrian, v_0,veh of a vehicle [m/s]
    ("gap_threshold", "REAL"),  # a pedestrian's tau_gap [s]
    ("waiting_time", "REAL"),  # in phase wait, at the kerb or on a lane line [s]
    ("lane_line_waiting_time", "REAL"),  # of which on a lane line [s]
    ("accepted_gaps", "TEXT"),  # JSON: the accepted t_gap per lane from its kerb [s]
    ("crossing_start_time", "REAL"),  # [s]
    ("finish_time", "REAL"),  # [s], NULL if it did not get across
    ("min_distance", "REAL"),  # to any road user of the other role [m]
    ("post_encroachment_times", "TEXT"),  # JSON: a pedestrian's PET per vehicle [s]
    ("collided", "INTEGER"),  # 0/1
    ("mean_speed", "REAL"),  # a vehicle's [m/s]
    ("min_speed", "REAL"),  # [m/s]
    ("efficiency", "REAL"),  # mean of min(v, v_0,veh) / v_0,veh over the steps
    ("time_over_speed", "REAL"),  # [s]
    ("max_abs_accel", "REAL"),  # [m/s^2]
    ("clear_time", "REAL"),  # its rear past the crosswalk [s]
)
AGENT_COLUMN_NAMES: tuple[str, ...] = tuple(name for name, _ in AGENT_COLUMNS)
#: The agent columns that hold lists, stored as JSON text.
AGENT_LIST_COLUMNS = ("accepted_gaps", "post_encroachment_times")
#: The columns that hold an episode's metrics (:meth:`vpi_marl.simulation.Simulation.metrics`).
METRIC_COLUMNS: tuple[str, ...] = COLUMN_NAMES[COLUMN_NAMES.index("collided") : -1]
#: 0.1.0's name of the ``condition`` column (its conditions were the controllers).
LEGACY_KEY = "controller"

DATABASE = "results.sqlite"
#: The stored configuration's keys that record the runs into a store, not the experiment:
#: the wall time of them all [s] and the last one's workers.
RUN_KEYS = ("wall_time_s", "workers")


def _columns(connection: sqlite3.Connection) -> list[str]:
    return [row[1] for row in connection.execute("PRAGMA table_info(episodes)")]


def is_legacy(connection: sqlite3.Connection) -> bool:
    """Whether the store was written by vpi_marl 0.1.0 (key column ``controller``)."""
    columns = _columns(connection)
    return LEGACY_KEY in columns and "condition" not in columns


def open_readonly(directory: str | Path) -> sqlite3.Connection:
    """Open the existing store of a run directory for reading only (any version's).

    The connection refuses every change (``PRAGMA query_only``), so the file stays as it
    is, byte for byte; closing it leaves no journal files behind.

    Raises:
        ValueError: if the directory holds no store, or a file that is not one.
    """
    path = Path(directory) / DATABASE
    if not path.is_file():
        raise ValueError(f"{directory} holds no results ({DATABASE} not found)")
    connection = sqlite3.connect(f"{path.resolve().as_uri()}?mode=rw", uri=True)
    try:
        connection.execute("PRAGMA query_only = ON")
        if "episodes" not in {row[0] for row in connection.execute(_TABLES)}:
            raise ValueError(f"{path} is not a results store (it has no table 'episodes')")
    except sqlite3.DatabaseError as error:
        connection.close()
        raise ValueError(f"{path} is not a results store ({error})") from None
    except ValueError:
        connection.close()
        raise
    return connection


_TABLES = "SELECT name FROM sqlite_master WHERE type = 'table'"


def connect(directory: str | Path) -> sqlite3.Connection:
    """Open (creating if needed) the store of a run directory, to add episodes.

    An empty ``agents`` table (a one-on-one run's) written before one of its columns
    was added is made anew with every column.

    Raises:
        ValueError: for a store written by vpi_marl 0.1.0, or by an earlier build without
            every column (an ``agents`` column only if it holds crowds); either is left as
            it is.
    """
    path = Path(directory)
    outdated_agents = False  # an empty agents table without every column: made anew
    if (path / DATABASE).is_file():
        check = open_readonly(path)
        try:
            legacy = is_legacy(check)
            present = _columns(check)
            agents = [row[1] for row in check.execute("PRAGMA table_info(agents)")]
            crowds = bool(agents) and check.execute("SELECT 1 FROM agents LIMIT 1").fetchone()
        finally:
            check.close()
        if legacy:
            raise ValueError(legacy_message(path))
        absent = [name for name in COLUMN_NAMES if name not in present]
        missing_agents = [name for name in AGENT_COLUMN_NAMES if agents and name not in agents]
        outdated_agents = bool(missing_agents) and not crowds
        if crowds:
            absent += [f"agents.{name}" for name in missing_agents]
        if present and absent:
            raise ValueError(
                f"{directory} holds results written before the column(s) {absent} were "
                f"added, to which this version cannot add episodes: `vpi-marl report "
                f"{directory}` still reads it; run the experiment again into a new "
                "directory (--out)"
            )
    path.mkdir(parents=True, exist_ok=True)
    connection = sqlite3.connect(path / DATABASE)
    connection.execute("PRAGMA journal_mode=WAL")
    connection.execute("PRAGMA synchronous=NORMAL")
    columns = ", ".join(f"{name} {kind}" for name, kind in COLUMNS)
    key = ", ".join(KEY_COLUMNS)
    with connection:
        connection.execute(f"CREATE TABLE IF NOT EXISTS episodes ({columns}, PRIMARY KEY ({key}))")
        connection.execute("CREATE TABLE IF NOT EXISTS config (key TEXT PRIMARY KEY, value TEXT)")
        agent_columns = ", ".join(f"{name} {kind}" for name, kind in AGENT_COLUMNS)
        if outdated_agents:  # a one-on-one run's: no rows to lose
            connection.execute("DROP TABLE agents")
        connection.execute(
            f"CREATE TABLE IF NOT EXISTS agents ({agent_columns}, PRIMARY KEY ({key}, agent))"
        )
    return connection


def legacy_message(directory: str | Path) -> str:
    """What to do with a 0.1.0 store one tried to add episodes to."""
    return (
        f"{directory} holds results written by vpi_marl 0.1.0 (keyed by controller), to "
        f"which this version cannot add episodes: `vpi-marl report {directory}` still "
        "reads it; run the experiment again into a new directory (--out) to continue "
        "with this version"
    )


def save_config(connection: sqlite3.Connection, config: Mapping[str, Any]) -> None:
    """Store the run's configuration (JSON values)."""
    with connection:
        connection.executemany(
            "INSERT OR REPLACE INTO config (key, value) VALUES (?, ?)",
            [(key, json.dumps(value)) for key, value in config.items()],
        )


def load_config(connection: sqlite3.Connection) -> dict[str, Any]:
    """The run's configuration as stored by :func:`save_config`."""
    return {key: json.loads(value) for key, value in connection.execute("SELECT * FROM config")}


def _selected(connection: sqlite3.Connection) -> list[str]:
    """The expressions that read :data:`COLUMN_NAMES` from this store's table."""
    present = set(_columns(connection))
    out = []
    for name in COLUMN_NAMES:
        if name in present:
            out.append(name)
        elif name == "condition" and LEGACY_KEY in present:
            out.append(f"{LEGACY_KEY} AS condition")
        else:
            out.append(f"NULL AS {name}")
    return out


def done_keys(connection: sqlite3.Connection) -> set[tuple[str, float, float, int]]:
    """The keys of every stored episode (failed ones included)."""
    keys = _selected(connection)[: len(KEY_COLUMNS)]
    query = f"SELECT {', '.join(keys)} FROM episodes"
    return {(c, float(d), float(s), int(r)) for c, d, s, r in connection.execute(query)}


def delete_failed(connection: sqlite3.Connection) -> int:
    """Delete the episodes stored with an error (to run them again); how many."""
    key = ", ".join(KEY_COLUMNS)
    with connection:
        connection.execute(
            f"DELETE FROM agents WHERE ({key}) IN "
            f"(SELECT {key} FROM episodes WHERE error IS NOT NULL)"
        )
        return connection.execute("DELETE FROM episodes WHERE error IS NOT NULL").rowcount


def count_failed(connection: sqlite3.Connection) -> int:
    """Episodes stored with an error."""
    return int(
        connection.execute("SELECT COUNT(*) FROM episodes WHERE error IS NOT NULL").fetchone()[0]
    )


def write_rows(connection: sqlite3.Connection, rows: Sequence[Mapping[str, Any]]) -> None:
    """Insert a batch of episode rows in one transaction (missing columns are NULL).

    A row's ``agents`` (a crowd episode's road users, dicts of
    :data:`AGENT_COLUMN_NAMES` less the key) go to the ``agents`` table in the same
    transaction.
    """
    placeholders = ", ".join("?" for _ in COLUMN_NAMES)
    values = [tuple(row.get(name) for name in COLUMN_NAMES) for row in rows]
    agents = [_agent_values(row, agent) for row in rows for agent in row.get("agents", ())]
    with connection:
        connection.executemany(
            f"INSERT INTO episodes ({', '.join(COLUMN_NAMES)}) VALUES ({placeholders})", values
        )
        connection.executemany(
            f"INSERT INTO agents ({', '.join(AGENT_COLUMN_NAMES)}) VALUES "
            f"({', '.join('?' for _ in AGENT_COLUMN_NAMES)})",
            agents,
        )


def _agent_values(row: Mapping[str, Any], agent: Mapping[str, Any]) -> tuple[Any, ...]:
    """An ``agents`` row: the episode's key, then the agent's columns (lists as JSON)."""
    values = {**agent, **{name: row[name] for name in KEY_COLUMNS}}
    for name in AGENT_LIST_COLUMNS:
        if values.get(name) is not None:
            values[name] = json.dumps(values[name])
    return tuple(values.get(name) for name in AGENT_COLUMN_NAMES)


def read_agents(connection: sqlite3.Connection) -> list[dict[str, Any]]:
    """Every stored road user of a crowd episode (:data:`AGENT_COLUMN_NAMES`), in order.

    Episode by episode in key order, then its pedestrians and its vehicles by number.

    Lists are read back from their JSON; a store without the table (written before it
    existed) has none, and a column the table lacks is None.
    """
    tables = {row[0] for row in connection.execute(_TABLES)}
    if "agents" not in tables:
        return []
    present = {row[1] for row in connection.execute("PRAGMA table_info(agents)")}
    selected = [name if name in present else f"NULL AS {name}" for name in AGENT_COLUMN_NAMES]
    # pedestrian_0, pedestrian_1, ..., pedestrian_10 (by number), then the vehicles
    number = "CAST(substr(agent, instr(agent, '_') + 1) AS INTEGER)"
    order = ", ".join((*KEY_COLUMNS, "role", number))
    query = f"SELECT {', '.join(selected)} FROM agents ORDER BY {order}"
    out = []
    for values in connection.execute(query):
        agent = dict(zip(AGENT_COLUMN_NAMES, values, strict=True))
        for name in AGENT_LIST_COLUMNS:
            if agent[name] is not None:
                agent[name] = json.loads(agent[name])
        out.append(agent)
    return out


def read_rows(connection: sqlite3.Connection) -> Iterator[dict[str, Any]]:
    """Every stored episode as a dict of :data:`COLUMN_NAMES`, in key order.

    A 0.1.0 store's ``controller`` is read as ``condition``, its ``extra`` as NULL.
    """
    query = f"SELECT {', '.join(_selected(connection))} FROM episodes ORDER BY "
    query += ", ".join(KEY_COLUMNS)
    for values in connection.execute(query):
        yield dict(zip(COLUMN_NAMES, values, strict=True))


def read_run(directory: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The configuration and every episode row of a run directory's store, read-only.

    Raises:
        ValueError: if the directory holds no store.
    """
    connection = open_readonly(directory)
    try:
        return load_config(connection), list(read_rows(connection))
    finally:
        connection.close()


def read_run_agents(directory: str | Path) -> list[dict[str, Any]]:
    """The ``agents`` rows of a run directory's store (:func:`read_agents`), read-only.

    Raises:
        ValueError: if the directory holds no store.
    """
    connection = open_readonly(directory)
    try:
        return read_agents(connection)
    finally:
        connection.close()


def extra_json(metrics: Mapping[str, Any]) -> str | None:
    """The ``extra`` column of an episode: ``metrics`` as JSON, None when empty.

    Values are numbers, text, booleans or None; numpy scalars are stored as numbers and
    non-finite numbers as null (JSON has no infinity or NaN).

    Raises:
        TypeError: for a value of another type, naming the metric.
    """
    if not metrics:
        return None
    out: dict[str, Any] = {}
    for name, value in metrics.items():
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, float) and not math.isfinite(value):
            value = None
        elif value is not None and not isinstance(value, bool | int | float | str):
            raise TypeError(
                f"the layer metric {name!r} = {value!r}: expected a number, text, a bool or None"
            )
        out[name] = value
    return json.dumps(out)


def extra_metrics(row: Mapping[str, Any]) -> dict[str, Any]:
    """The layers' extra metrics of a stored row (``{}`` when there are none)."""
    text = row.get("extra")
    return dict(json.loads(text)) if text else {}


def export_csv(
    rows: Iterable[Mapping[str, Any]],
    path: str | Path,
    columns: Sequence[str] = COLUMN_NAMES,
) -> None:
    """Write rows as CSV: every column, ``extra`` as its JSON text.

    ``columns`` are the episodes' by default; :data:`AGENT_COLUMN_NAMES` for agents,
    whose lists are written as JSON.
    """
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        writer.writerows(
            {k: json.dumps(v) if isinstance(v, list) else v for k, v in row.items()} for row in rows
        )


def export_parquet(rows: Iterable[Mapping[str, Any]], path: str | Path) -> bool:
    """Write episode rows as Parquet if pyarrow is installed; whether it was written."""
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        return False
    table = pyarrow.Table.from_pylist([dict(row) for row in rows])
    pyarrow.parquet.write_table(table, path)
    return True
