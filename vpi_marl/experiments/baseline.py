"""The paper's baseline experiment: the grid x the conditions x replicates, in parallel.

Every episode is a task ``(condition, d_front, speed, replicate)``. Its pedestrian draws
(tau_gap, v0) come from a generator seeded by ``(seed, d_front, speed, replicate)``
alone, so they are the same for every condition (common random numbers) and the results
do not depend on the number of workers, the backend or the order of execution; the same
generator then seeds the layers that draw random numbers
(:meth:`vpi_marl.simulation.Simulation.reset`). Tasks run in chunks: in this process
(one worker), in a process pool, or on Ray; each finished chunk is written to the store
in one transaction, so an interrupted run resumes with exactly the missing episodes. An
exception in an episode (a broken plugin, say) is recorded with the episode and the run
goes on. What runs is an :class:`~vpi_marl.experiments.config.ExperimentConfig`.
"""

from __future__ import annotations

import concurrent.futures
import ctypes
import ctypes.util
import importlib.util
import json
import math
import signal
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vpi_marl.experiments import store
from vpi_marl.experiments.config import ExperimentConfig, parameter_differences
from vpi_marl.failures import layer_failure
from vpi_marl.params import Params
from vpi_marl.scenario import sample_scenario
from vpi_marl.simulation import Simulation, build_layers

__all__ = [
    "BACKENDS",
    "CHUNK",
    "ExperimentConfig",
    "RunSummary",
    "Task",
    "run_chunk",
    "run_episode_task",
    "run_experiment",
    "scenario_seed",
    "tasks",
]

BACKENDS = ("process", "ray")
PR_SET_PDEATHSIG = 1  # prctl option: the signal a process gets when its parent dies
#: Episodes per task chunk: large enough to amortise the dispatch, small enough to keep
#: the losses of a kill and the memory in flight small.
CHUNK = 60

#: One episode: ``(condition, d_front [m], speed [m/s], replicate)``.
Task = tuple[str, float, float, int]


def tasks(config: ExperimentConfig) -> Iterator[Task]:
    """Every episode of a resolved configuration, replicate-major."""
    names = config.names()
    for replicate in range(config.episodes):
        for d_front in config.d_fronts:
            for speed in config.speeds:
                for name in names:
                    yield name, d_front, speed, replicate


def scenario_seed(
    seed: int, d_front: float, speed: float, replicate: int
) -> np.random.SeedSequence:
    """The seed of one replicate of one grid cell (the same for every condition)."""
    return np.random.SeedSequence([seed, round(d_front * 1000), round(speed * 1000), replicate])


# -- the work of one worker ---------------------------------------------------------------
_simulations: dict[tuple[str, str, str, str], Simulation] = {}


def _simulation(
    config: ExperimentConfig, params: Params, layers: Mapping[str, Any], run: str
) -> Simulation:
    """This worker's simulation of a condition's ``layers`` (every kind's spec), built once.

    Kept for the run ``run`` only: the first task of another run forgets them and
    rebuilds its layers, so a plugin registered again or a checkpoint written again
    since is the one it uses.
    """
    if _simulations and next(iter(_simulations))[0] != run:
        _simulations.clear()
    key = (
        run,
        config.preset,
        json.dumps(dict(config.overrides), sort_keys=True),
        json.dumps(dict(layers), sort_keys=True),
    )
    sim = _simulations.get(key)
    if sim is None:
        sim = _simulations[key] = Simulation(params, build_layers(params, **layers))
    return sim


def run_episode_task(
    config: ExperimentConfig,
    params: Params,
    task: Task,
    layers: Mapping[str, Any],
    run: str,
) -> dict[str, Any]:
    """One episode of the condition with ``layers`` as a store row.

    An exception is recorded in ``error``, naming the layer that raised it and its
    distribution when a layer did (:func:`vpi_marl.failures.layer_failure`). The fixed
    metric columns
    (:data:`~vpi_marl.experiments.store.METRIC_COLUMNS`) come from the episode's
    metrics; every other metric the layers report goes to ``extra``.
    """
    name, d_front, speed, replicate = task
    row: dict[str, Any] = {
        "condition": name,
        "d_front": d_front,
        "speed": speed,
        "replicate": replicate,
        "seed": config.seed,
    }
    try:
        rng = np.random.default_rng(scenario_seed(config.seed, d_front, speed, replicate))
        scenario = sample_scenario(params, rng, {"d_front": d_front, "vehicle_speed": speed})
        row["gap_threshold"] = scenario.gap_threshold
        row["ped_desired_speed"] = scenario.ped_desired_speed
        sim = _simulation(config, params, layers, run)
        sim.reset(scenario, rng)
        sim.run()
        metrics = sim.metrics()
        reported = sim.layer_metrics()
        extra = store.extra_json(
            {key: value for key, value in reported.items() if key not in store.METRIC_COLUMNS}
        )
    except (Exception, SystemExit) as error:  # recorded, and the run goes on
        row["error"] = layer_failure(error) or f"{type(error).__name__}: {error}"
        return row
    for column in store.METRIC_COLUMNS:
        if column in metrics:
            row[column] = metrics[column]
    row["collided"] = int(metrics["collided"])
    row.setdefault("mpc_infeasible_steps", 0)
    row["extra"] = extra
    return row


def run_chunk(config_data: dict[str, Any], chunk: Sequence[Task], run: str) -> list[dict[str, Any]]:
    """Run a chunk of tasks of a resolved configuration's :meth:`~ExperimentConfig.as_dict`.

    This runs in a worker process, a Ray task or this process; ``run`` identifies the
    run, whose layers a worker builds once.
    """
    config = ExperimentConfig.from_dict(config_data)
    params = config.params()
    layers = {condition.name: condition.layers for condition in config.conditions}
    return [run_episode_task(config, params, task, layers[task[0]], run) for task in chunk]


# -- running and storing -------------------------------------------------------------------
@dataclass
class RunSummary:
    """What a run did."""

    out: Path
    total: int  #: episodes in the configuration
    skipped: int  #: already in the store (resume)
    ran: int  #: run now
    failed: int  #: of those, recorded with an error
    wall_time: float  #: [s]
    failed_in_store: int = 0  #: episodes with an error in the whole store, after the run

    @property
    def episodes_per_second(self) -> float:
        """Episodes run now per wall-clock second."""
        return self.ran / self.wall_time if self.wall_time > 0 else math.inf


def _chunks(items: Iterator[Task], size: int) -> Iterator[list[Task]]:
    chunk: list[Task] = []
    for item in items:
        chunk.append(item)
        if len(chunk) == size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def run_experiment(
    config: ExperimentConfig,
    out: str | Path,
    *,
    workers: int = 1,
    backend: str = "process",
    ray_address: str | None = None,
    resume: bool = False,
    retry_failed: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> RunSummary:
    """Run every missing episode of ``config`` and store it under ``out``.

    Args:
        config: the experiment.
        out: the run directory (``results.sqlite`` inside).
        workers: worker processes (process backend) or concurrent Ray tasks.
        backend: "process" or "ray" (the ``ray`` extra).
        ray_address: an existing Ray cluster; None starts a local one.
        resume: continue a run stored in ``out``; without it, ``out`` must be empty.
        retry_failed: with ``resume``, run the episodes stored with an error again.
        progress: called as ``progress(done, total)`` after every stored chunk.

    Raises:
        ValueError: for an invalid configuration, backend or worker count, a run
            directory that already holds results (without ``resume``) or holds a
            different configuration.
    """
    config = config.resolved()
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}: expected one of {list(BACKENDS)}")
    if backend == "ray" and importlib.util.find_spec("ray") is None:
        raise ValueError("backend = 'ray' needs Ray: pip install 'vpi-marl[ray]'")
    if workers < 1:
        raise ValueError(f"workers = {workers!r}: must be >= 1")
    requested = config.as_dict()
    stored_wall = _check_store(out, requested, resume)  # read-only: nothing written yet
    connection = store.connect(out)
    try:
        if retry_failed:
            store.delete_failed(connection)
        done = store.done_keys(connection)
        store.save_config(connection, requested)
        total = config.episodes * len(config.d_fronts) * len(config.speeds)
        total *= len(config.conditions)
        todo = (task for task in tasks(config) if task not in done)  # lazily: flat memory
        remaining = total - len(done)
        start = time.perf_counter()
        ran = failed = 0
        for rows in _execute(config, todo, workers, backend, ray_address):
            store.write_rows(connection, rows)
            ran += len(rows)
            failed += sum(row.get("error") is not None for row in rows)
            if progress is not None:
                progress(ran, remaining)
        wall = time.perf_counter() - start
        store.save_config(connection, {"wall_time_s": stored_wall + wall})
        failed_in_store = store.count_failed(connection)
    finally:
        connection.close()
    return RunSummary(Path(out), total, total - remaining, ran, failed, wall, failed_in_store)


def _check_store(out: str | Path, requested: dict[str, Any], resume: bool) -> float:
    """Check that the run may go into ``out``; the wall time [s] stored there so far.

    Raises:
        ValueError: for a 0.1.0 store, a store with episodes without ``resume``, or one
            of a different configuration.
    """
    if not (Path(out) / store.DATABASE).is_file():
        return 0.0
    connection = store.open_readonly(out)
    try:
        if store.is_legacy(connection):
            raise ValueError(store.legacy_message(out))
        stored = store.load_config(connection)
        count = len(store.done_keys(connection))
    finally:
        connection.close()
    stored_wall = float(stored.pop("wall_time_s", 0.0))
    if count and not resume:
        raise ValueError(
            f"{out} already holds {count} episodes: pass resume=True (--resume) to "
            "continue that run, or choose another output directory"
        )
    if stored and stored != requested:
        raise ValueError(
            f"{out} holds a different configuration ({'; '.join(_differences(stored, requested))}"
            "): choose another output directory"
        )
    return stored_wall


def _differences(stored: Mapping[str, Any], requested: Mapping[str, Any]) -> list[str]:
    """What differs between two stored configurations, condition by condition."""
    out = []
    for key in sorted(stored.keys() | requested.keys()):
        mine, theirs = stored.get(key), requested.get(key)
        if mine == theirs:
            continue
        if key == "parameters":
            out += parameter_differences(mine, theirs if isinstance(theirs, Mapping) else {})
        elif key == "conditions" and isinstance(mine, dict) and isinstance(theirs, dict):
            if list(mine) != list(theirs):
                out.append(f"conditions: stored {list(mine)}, requested {list(theirs)}")
            out += [
                f"condition {name!r}: stored {mine[name]!r}, requested {theirs[name]!r}"
                for name in mine
                if name in theirs and mine[name] != theirs[name]
            ]
        else:
            out.append(f"{key}: stored {mine!r}, requested {theirs!r}")
    return out


def _execute(
    config: ExperimentConfig,
    todo: Iterator[Task],
    workers: int,
    backend: str,
    ray_address: str | None,
) -> Iterator[list[dict[str, Any]]]:
    data = config.as_dict()
    run = uuid.uuid4().hex
    chunks = _chunks(todo, CHUNK)
    if backend == "ray":
        yield from _execute_on_ray(data, chunks, workers, ray_address, run)
    elif workers == 1:
        for chunk in chunks:
            yield run_chunk(data, chunk, run)
    else:
        with concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, initializer=_die_with_parent
        ) as pool:
            yield from _bounded(
                lambda chunk: pool.submit(run_chunk, data, chunk, run), chunks, 2 * workers
            )


def _die_with_parent() -> None:
    """Pool initializer: a worker ends when the run is killed (Linux; elsewhere a no-op)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


def _bounded(
    submit: Callable[[list[Task]], concurrent.futures.Future[list[dict[str, Any]]]],
    chunks: Iterator[list[Task]],
    in_flight: int,
) -> Iterator[list[dict[str, Any]]]:
    """Results of ``submit(chunk)`` as they finish, with at most ``in_flight`` pending."""
    pending: set[concurrent.futures.Future[list[dict[str, Any]]]] = set()
    for chunk in chunks:
        pending.add(submit(chunk))
        if len(pending) >= in_flight:
            finished, pending = concurrent.futures.wait(
                pending, return_when=concurrent.futures.FIRST_COMPLETED
            )
            for future in finished:
                yield future.result()
    for future in concurrent.futures.as_completed(pending):
        yield future.result()


def _execute_on_ray(
    data: dict[str, Any],
    chunks: Iterator[list[Task]],
    workers: int,
    ray_address: str | None,
    run: str,
) -> Iterator[list[dict[str, Any]]]:
    try:
        import ray
    except ImportError as error:
        raise ValueError("backend = 'ray' needs Ray: pip install 'vpi-marl[ray]'") from error
    started_here = not ray.is_initialized()
    if started_here:
        if ray_address is None:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=ray_address, log_to_driver=False)
    try:
        remote = ray.remote(run_chunk)
        pending: list[Any] = []
        for chunk in chunks:
            pending.append(remote.remote(data, chunk, run))
            if len(pending) >= 2 * workers:
                finished, pending = ray.wait(pending, num_returns=1)
                yield from ray.get(finished)
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            yield from ray.get(finished)
    finally:
        if started_here:
            ray.shutdown()
