"""The results store: its columns, extra metrics, 0.1.0 stores read as they are, exports."""

import csv
import json
import math
import os
import sqlite3

import numpy as np
import pytest

from tests.experiments.helpers import STORE_010, old_store
from vpi_marl.experiments import store


def _row(condition="vkc", replicate=0, **values):
    return {"condition": condition, "d_front": 21.5, "speed": 10.0, "replicate": replicate,
            "seed": 0, **values}  # fmt: skip


def test_the_key_is_the_condition_and_extra_is_the_last_column(tmp_path):
    assert store.KEY_COLUMNS == ("condition", "d_front", "speed", "replicate")
    assert store.COLUMN_NAMES[-1] == "extra"
    assert "mpc_infeasible_steps" in store.METRIC_COLUMNS
    assert store.METRIC_COLUMNS[0] == "collided" and "extra" not in store.METRIC_COLUMNS
    connection = store.connect(tmp_path)
    try:
        store.write_rows(connection, [_row(extra='{"a": 1}'), _row("oac", min_distance=2.0)])
        rows = list(store.read_rows(connection))
        assert store.done_keys(connection) == {("vkc", 21.5, 10.0, 0), ("oac", 21.5, 10.0, 0)}
    finally:
        connection.close()
    assert [r["condition"] for r in rows] == ["oac", "vkc"]  # key order
    assert [store.extra_metrics(r) for r in rows] == [{}, {"a": 1}]


def test_extra_json_keeps_numbers_text_and_booleans():
    assert store.extra_json({}) is None
    text = store.extra_json(
        {"n": np.int64(3), "x": np.float32(0.5), "inf": math.inf, "nan": math.nan, "ok": True,
         "s": "calm", "none": None}
    )  # fmt: skip
    assert json.loads(text) == {"n": 3, "x": 0.5, "inf": None, "nan": None, "ok": True,
                                "s": "calm", "none": None}  # fmt: skip
    with pytest.raises(TypeError, match=r"the layer metric 'v' = \[1, 2\]: expected a number"):
        store.extra_json({"v": [1, 2]})


def test_a_010_store_is_read_as_it_is_with_its_key_named_condition(tmp_path):
    directory = old_store(tmp_path / "old")
    before = (directory / store.DATABASE).read_bytes()
    config, rows = store.read_run(directory)
    assert config["version"] == "0.1.0" and config["controllers"] == ["vkc", "oac", "mpc"]
    assert len(rows) == 12 and list(rows[0]) == list(store.COLUMN_NAMES)
    assert {r["condition"] for r in rows} == {"vkc", "oac", "mpc"}
    assert all(r["extra"] is None for r in rows)
    connection = store.open_readonly(directory)
    try:
        assert store.is_legacy(connection)
        assert len(store.done_keys(connection)) == 12
        with pytest.raises(Exception, match="readonly"):
            connection.execute("DELETE FROM episodes")
    finally:
        connection.close()
    assert (directory / store.DATABASE).read_bytes() == before
    assert os.listdir(directory) == [store.DATABASE]  # no journal files left behind


def test_the_fixture_is_the_010_layout():
    assert sorted(os.listdir(STORE_010)) == [store.DATABASE]


def test_opening_a_missing_store_is_an_error_and_creates_nothing(tmp_path):
    with pytest.raises(ValueError, match="holds no results"):
        store.read_run(tmp_path / "nothing")
    assert not (tmp_path / "nothing").exists()


def test_exports_have_the_condition_and_extra_columns(tmp_path):
    rows = [
        {**dict.fromkeys(store.COLUMN_NAMES), **_row(extra='{"a": 1}')},
        {**dict.fromkeys(store.COLUMN_NAMES), **_row("oac")},
    ]
    store.export_csv(rows, tmp_path / "r.csv")
    read = list(csv.DictReader(open(tmp_path / "r.csv")))
    assert list(read[0]) == list(store.COLUMN_NAMES)
    assert [r["condition"] for r in read] == ["vkc", "oac"]
    assert read[0]["extra"] == '{"a": 1}' and read[1]["extra"] == ""
    pyarrow = pytest.importorskip("pyarrow.parquet", reason="the parquet extra")
    assert store.export_parquet(rows, tmp_path / "r.parquet")
    table = pyarrow.read_table(tmp_path / "r.parquet")
    assert table.column("condition").to_pylist() == ["vkc", "oac"]
    assert table.column("extra").to_pylist() == ['{"a": 1}', None]


def test_a_file_that_is_not_a_store_is_an_error(tmp_path):
    (tmp_path / store.DATABASE).write_text("not a database")
    with pytest.raises(ValueError, match="is not a results store"):
        store.read_run(tmp_path)
    other = tmp_path / "other"
    other.mkdir()
    sqlite3.connect(other / store.DATABASE).execute("CREATE TABLE t (x)").connection.close()
    with pytest.raises(ValueError, match="has no table 'episodes'"):
        store.read_run(other)


def test_a_store_without_the_newer_columns_is_read_but_not_added_to(tmp_path):
    columns = [(n, k) for n, k in store.COLUMNS if n not in ("efficiency", "time_over_speed")]
    connection = sqlite3.connect(tmp_path / store.DATABASE)
    with connection:
        defined = ", ".join(f"{name} {kind}" for name, kind in columns)
        connection.execute(f"CREATE TABLE episodes ({defined})")
        connection.execute("CREATE TABLE config (key TEXT PRIMARY KEY, value TEXT)")
        connection.execute(
            "INSERT INTO episodes (condition, d_front, speed, replicate, seed, mean_speed) "
            "VALUES ('oac', 21.5, 4.0, 0, 0, 3.9)"
        )
    connection.close()
    before = (tmp_path / store.DATABASE).read_bytes()
    with pytest.raises(ValueError, match=r"written before the column\(s\) \['efficiency', "):
        store.connect(tmp_path)
    assert (tmp_path / store.DATABASE).read_bytes() == before
    _, (row,) = store.read_run(tmp_path)
    assert (row["mean_speed"], row["efficiency"], row["time_over_speed"]) == (3.9, None, None)


def test_road_users_are_written_with_their_episode_and_deleted_with_its_failure(tmp_path):
    agents = [
        {"agent": "pedestrian_0", "role": "pedestrian", "accepted_gaps": [4.5, None]},
        {"agent": "vehicle_0", "role": "vehicle", "lane": 1, "efficiency": 0.8},
    ]
    connection = store.connect(tmp_path)
    store.write_rows(
        connection,
        [_row(replicate=0, agents=agents), _row(replicate=1, error="boom", agents=agents[:1])],
    )
    assert [(a["replicate"], a["agent"]) for a in store.read_agents(connection)] == [
        (0, "pedestrian_0"),
        (0, "vehicle_0"),
        (1, "pedestrian_0"),
    ]
    (pedestrian, vehicle, _) = store.read_agents(connection)
    assert pedestrian["accepted_gaps"] == [4.5, None] and pedestrian["lane"] is None
    assert (vehicle["lane"], vehicle["efficiency"], vehicle["accepted_gaps"]) == (1, 0.8, None)
    with pytest.raises(sqlite3.IntegrityError):  # one transaction: the episode is not kept
        store.write_rows(connection, [_row(replicate=2, agents=[agents[0], agents[0]])])
    assert len(store.done_keys(connection)) == 2
    assert store.delete_failed(connection) == 1
    assert [a["replicate"] for a in store.read_agents(connection)] == [0, 0]
    connection.close()
    store.export_csv(store.read_run_agents(tmp_path), tmp_path / "agents.csv",
                     store.AGENT_COLUMN_NAMES)  # fmt: skip
    with open(tmp_path / "agents.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert json.loads(rows[0]["accepted_gaps"]) == [4.5, None]


def test_a_store_from_before_the_agents_table_has_no_road_users(tmp_path):
    assert store.read_run_agents(old_store(tmp_path)) == []


def test_an_agents_table_without_the_newer_columns_is_read_but_not_added_to(tmp_path):
    connection = store.connect(tmp_path)
    with connection:
        connection.execute("ALTER TABLE agents DROP COLUMN layer")
    connection.execute(
        "INSERT INTO agents (condition, d_front, speed, replicate, agent, role, lane) "
        "VALUES ('oac', 21.5, 10.0, 0, 'vehicle_0', 'vehicle', 1)"
    )
    connection.commit()
    connection.close()
    (agent,) = store.read_run_agents(tmp_path)
    assert (agent["lane"], agent["layer"]) == (1, None)
    with pytest.raises(ValueError, match=r"written before the column\(s\) \['agents.layer'\]"):
        store.connect(tmp_path)


def test_an_empty_agents_table_without_the_newer_columns_is_made_anew(tmp_path):
    # a one-on-one run's store: resuming it needs no crowd column
    connection = store.connect(tmp_path)
    with connection:
        connection.execute("ALTER TABLE agents DROP COLUMN appearance_time")
    connection.close()
    connection = store.connect(tmp_path)
    columns = [row[1] for row in connection.execute("PRAGMA table_info(agents)")]
    connection.close()
    assert columns == list(store.AGENT_COLUMN_NAMES)
