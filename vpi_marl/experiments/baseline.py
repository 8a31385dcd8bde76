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

Two engines run the chunks and give the same rows to the last bit. The single engine
(:class:`~vpi_marl.simulation.Simulation`) runs chunks of :data:`CHUNK` episodes one by
one. The batched engine (the default) runs chunks of :data:`CHUNK` episodes of one
condition each, a chunk's episodes of a condition in one
:class:`~vpi_marl.batched.engine.BatchedSimulation` of up to :data:`BATCH` rows (the next
episode starting in each row whose episode has ended); an exception in a batched step
stops every row, so the condition's unfinished episodes of the chunk then run one by one
on the single engine, where each failing episode is recorded as it is there.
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
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from vpi_marl.batched.adapter import PerEpisodeAdapterWarning
from vpi_marl.batched.engine import BatchedSimulation
from vpi_marl.crowd.engine import CrowdSimulation
from vpi_marl.crowd.scenario import is_crowd
from vpi_marl.experiments import store
from vpi_marl.experiments.config import ExperimentConfig, parameter_differences
from vpi_marl.experiments.crowds import crowd_row, crowd_simulation
from vpi_marl.failures import layer_failure
from vpi_marl.params import Params
from vpi_marl.protocols import CrowdScenarioSampler, ScenarioSampler
from vpi_marl.scenario import Scenario
from vpi_marl.simulation import Simulation, build_layers
from vpi_marl.specs import LayerSpec

__all__ = [
    "BACKENDS",
    "BATCH",
    "CHUNK",
    "ENGINES",
    "ExperimentConfig",
    "RunSummary",
    "Task",
    "run_batched_tasks",
    "run_chunk",
    "run_episode_task",
    "run_experiment",
    "scenario_seed",
    "tasks",
]

BACKENDS = ("process", "ray")
#: The engines that run a chunk: the batched one (the default) and the single-episode one.
ENGINES = ("batched", "single")
PR_SET_PDEATHSIG = 1  # prctl option: the signal a process gets when its parent dies
#: Episodes per task chunk: large enough to amortise the dispatch (and, of one condition,
#: the batched step), small enough to keep the losses of a kill and the memory in flight
#: small.
CHUNK = 60
#: The most rows of a batched engine: a chunk's episodes of a condition beyond it wait for
#: a row whose episode has ended.
BATCH = 64

#: One episode: ``(condition, d_front [m], speed [m/s], replicate)``.
Task = tuple[str, float, float, int]
#: What runs a condition's episodes: one at a time, batched, or crowds.
Engine = Simulation | BatchedSimulation | CrowdSimulation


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
#: This worker's engines, by run, experiment, condition layers and rows (None: single);
#: None for a condition whose layers cannot run batched.
_simulations: dict[tuple[str, str, str, str, int | None], Engine | None] = {}


def _engine(
    config: ExperimentConfig,
    params: Params,
    layers: Mapping[str, Any],
    run: str,
    num_envs: int | None = None,
) -> Engine | None:
    """This worker's engine for a condition's ``layers`` (every kind's spec), built once.

    A :class:`Simulation`, or with ``num_envs`` a :class:`BatchedSimulation` of that many
    rows: its layers without a batched form run one copy per episode, silently
    (docs/experiments.md); None if one of them cannot be copied either (its
    :class:`ValueError`). A crowd scenario's is a
    :class:`~vpi_marl.crowd.engine.CrowdSimulation` of ``num_envs`` rows, or one. Kept
    for the run ``run`` only: the first task of another run forgets them and rebuilds
    its layers, so a plugin registered again or a checkpoint written again since is the
    one it uses.
    """
    if _simulations and next(iter(_simulations))[0] != run:
        _simulations.clear()
    key = _engine_key(config, layers, run, num_envs)
    if key not in _simulations:
        sampler = LayerSpec.of("scenario", layers["scenario"]).build(params)
        if is_crowd(sampler):  # the crowd engine, one row for the single engine's episodes
            _simulations[key] = crowd_simulation(params, sampler, layers, num_envs or 1)
            return _simulations[key]
        built = build_layers(params, **layers)
        if num_envs is None:
            _simulations[key] = Simulation(params, built)
        else:
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", PerEpisodeAdapterWarning)
                    _simulations[key] = BatchedSimulation(params, built, num_envs)
            except ValueError:  # a layer neither batched nor copyable: the single engine
                _simulations[key] = None
    return _simulations[key]


def _engine_key(
    config: ExperimentConfig, layers: Mapping[str, Any], run: str, num_envs: int | None
) -> tuple[str, str, str, str, int | None]:
    return (
        run,
        config.preset,
        json.dumps(dict(config.overrides), sort_keys=True),
        json.dumps(dict(layers), sort_keys=True),
        num_envs,
    )


def _simulation(
    config: ExperimentConfig, params: Params, layers: Mapping[str, Any], run: str
) -> Simulation | CrowdSimulation:
    """This worker's single-episode simulation of a condition's ``layers``."""
    return cast(Simulation | CrowdSimulation, _engine(config, params, layers, run))


def _task_row(config: ExperimentConfig, task: Task) -> dict[str, Any]:
    """The key columns of a task's row."""
    name, d_front, speed, replicate = task
    return {
        "condition": name,
        "d_front": d_front,
        "speed": speed,
        "replicate": replicate,
        "seed": config.seed,
    }


def _draw(
    config: ExperimentConfig,
    sampler: ScenarioSampler | CrowdScenarioSampler,
    task: Task,
    row: dict[str, Any],
) -> tuple[Any, np.random.Generator]:
    """The task's scenario from the condition's scenario layer, and its generator.

    The generator is :func:`scenario_seed`'s; a one-on-one scenario's pedestrian draws
    go to ``row`` (a crowd's are its ``agents`` rows).
    """
    _, d_front, speed, replicate = task
    rng = np.random.default_rng(scenario_seed(config.seed, d_front, speed, replicate))
    scenario = sampler.sample(rng, {"d_front": d_front, "vehicle_speed": speed})
    if isinstance(scenario, Scenario):
        row["gap_threshold"] = scenario.gap_threshold
        row["ped_desired_speed"] = scenario.ped_desired_speed
    return scenario, rng


def _complete(
    row: dict[str, Any], metrics: Mapping[str, Any], reported: Mapping[str, Any]
) -> dict[str, Any]:
    """``row`` with the episode's metrics: the fixed columns, the layers' others in ``extra``."""
    extra = store.extra_json(
        {key: value for key, value in reported.items() if key not in store.METRIC_COLUMNS}
    )
    for column in store.METRIC_COLUMNS:
        if column in metrics:
            row[column] = metrics[column]
    row["collided"] = int(metrics["collided"])
    row.setdefault("mpc_infeasible_steps", 0)
    row["extra"] = extra
    return row


def run_episode_task(
    config: ExperimentConfig,
    params: Params,
    task: Task,
    layers: Mapping[str, Any],
    run: str,
) -> dict[str, Any]:
    """One episode of the condition with ``layers`` as a store row, on the single engine.

    An exception is recorded in ``error``, naming the layer that raised it and its
    distribution when a layer did (:func:`vpi_marl.failures.layer_failure`). The fixed
    metric columns
    (:data:`~vpi_marl.experiments.store.METRIC_COLUMNS`) come from the episode's
    metrics; every other metric the layers report goes to ``extra``.
    """
    row = _task_row(config, task)
    try:
        sim = _simulation(config, params, layers, run)
        if isinstance(sim, CrowdSimulation):  # the crowd engine's one form: a batch of one
            done: dict[Task, dict[str, Any]] = {}
            _run_batch(config, sim, [task], done)
            return done[task]
        scenario, rng = _draw(config, sim.layers.scenario, task, row)
        sim.reset(scenario, rng)
        sim.run()
        return _complete(row, sim.metrics(), sim.layer_metrics())
    except (Exception, SystemExit) as error:  # recorded, and the run goes on
        return {**row, "error": layer_failure(error) or f"{type(error).__name__}: {error}"}


def run_batched_tasks(
    config: ExperimentConfig,
    params: Params,
    chunk: Sequence[Task],
    layers: Mapping[str, Any],
    run: str,
) -> list[dict[str, Any]]:
    """The rows of ``chunk``'s episodes of one condition (``layers``), run batched.

    The episodes run in one :class:`BatchedSimulation` of ``min(BATCH, len(chunk))``
    rows, each next episode starting in a row whose episode has ended. After an
    exception (any row's: they step together) the episodes not yet finished run on the
    single engine (:func:`run_episode_task`), which records each failing one; so do all
    of them when a layer can run neither batched nor one copy per episode.
    """
    done: dict[Task, dict[str, Any]] = {}
    num_envs = min(BATCH, len(chunk))
    key = None
    try:
        key = _engine_key(config, layers, run, num_envs)
        sim = _engine(config, params, layers, run, num_envs)
        if isinstance(sim, BatchedSimulation | CrowdSimulation):
            _run_batch(config, sim, chunk, done)
    except (Exception, SystemExit):  # the unfinished episodes run one by one, below
        if key is not None:
            _simulations.pop(key, None)  # no engine left half-stepped
    return [
        done[task] if task in done else run_episode_task(config, params, task, layers, run)
        for task in chunk
    ]


def _run_batch(
    config: ExperimentConfig,
    sim: BatchedSimulation | CrowdSimulation,
    chunk: Sequence[Task],
    done: dict[Task, dict[str, Any]],
) -> None:
    """Run ``chunk`` in ``sim``, refilling ended rows; each finished row goes to ``done``."""
    queue = iter(chunk)
    owners: list[tuple[Task, dict[str, Any]]] = [(chunk[0], {})] * sim.num_envs
    sampler = sim.layers.scenario if isinstance(sim, BatchedSimulation) else sim.sampler
    assert sampler is not None  # the experiment builds crowd engines from their scenario

    def start(rows: Sequence[int]) -> None:
        started, scenarios, rngs = [], [], []
        for i, task in zip(rows, queue, strict=False):  # until the queue is empty
            row = _task_row(config, task)
            scenario, rng = _draw(config, sampler, task, row)
            owners[i] = (task, row)
            started.append(i)
            scenarios.append(scenario)
            rngs.append(rng)
        if not started:
            return
        sim.reset(started, scenarios, rngs)

    start(range(sim.num_envs))
    while sim.running.any():
        was = sim.running.copy()
        sim.step()
        ended = np.flatnonzero(was & ~sim.running).tolist()
        for i in ended:
            task, row = owners[i]
            if isinstance(sim, CrowdSimulation):
                done[task] = crowd_row(row, sim.metrics(i))
            else:
                done[task] = _complete(row, sim.metrics(i), sim.layer_metrics(i))
        start(ended)


def run_chunk(
    config_data: dict[str, Any], chunk: Sequence[Task], run: str, engine: str = "batched"
) -> list[dict[str, Any]]:
    """Run a chunk of tasks of a resolved configuration's :meth:`~ExperimentConfig.as_dict`.

    This runs in a worker process, a Ray task or this process; ``run`` identifies the
    run, whose layers a worker builds once; ``engine`` is one of :data:`ENGINES`. The
    rows come in the chunk's order.
    """
    config = ExperimentConfig.from_dict(config_data)
    params = config.params()
    layers = {condition.name: condition.layers for condition in config.conditions}
    if engine == "single":
        return [run_episode_task(config, params, task, layers[task[0]], run) for task in chunk]
    rows: dict[Task, dict[str, Any]] = {}
    for name in dict.fromkeys(task[0] for task in chunk):
        of_condition = [task for task in chunk if task[0] == name]
        batch = run_batched_tasks(config, params, of_condition, layers[name], run)
        rows.update(zip(of_condition, batch, strict=True))
    return [rows[task] for task in chunk]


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


def _condition_chunks(items: Iterator[Task], size: int) -> Iterator[list[Task]]:
    """``items`` in chunks of ``size`` tasks of one condition each (the rest at the end)."""
    pending: dict[str, list[Task]] = {}
    for item in items:
        chunk = pending.setdefault(item[0], [])
        chunk.append(item)
        if len(chunk) == size:
            yield pending.pop(item[0])
    yield from pending.values()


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
    engine: str = "batched",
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
        engine: "batched" or "single" (:data:`ENGINES`): the same rows either way.

    Raises:
        ValueError: for an invalid configuration, backend, engine or worker count, a run
            directory that already holds results (without ``resume``) or holds a
            different configuration.
    """
    config = config.resolved()
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}: expected one of {list(BACKENDS)}")
    if backend == "ray" and importlib.util.find_spec("ray") is None:
        raise ValueError("backend = 'ray' needs Ray: pip install 'vpi-marl[ray]'")
    if engine not in ENGINES:
        raise ValueError(f"engine = {engine!r}: expected one of {list(ENGINES)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r}: expected an integer >= 1")
    check_run_directory(out)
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
        for rows in _execute(config, todo, workers, backend, ray_address, engine):
            store.write_rows(connection, rows)
            ran += len(rows)
            failed += sum(row.get("error") is not None for row in rows)
            if progress is not None:
                progress(ran, remaining)
        wall = time.perf_counter() - start
        store.save_config(connection, {"wall_time_s": stored_wall + wall, "workers": workers})
        failed_in_store = store.count_failed(connection)
    finally:
        connection.close()
    return RunSummary(Path(out), total, total - remaining, ran, failed, wall, failed_in_store)


def check_run_directory(out: str | Path) -> None:
    """Raise ValueError unless ``out`` is a directory, or can be made one.

    Raises:
        ValueError: for a file at ``out`` or at one of its parents, naming it.
    """
    path = Path(out)
    for where in (path, *path.parents):
        if where.exists():
            if not where.is_dir():
                raise ValueError(
                    f"out = {str(out)!r}: {str(where)!r} is a file; the run directory must "
                    "be a directory, or a path where one can be made"
                )
            return


def _check_store(out: str | Path, requested: dict[str, Any], resume: bool) -> float:
    """Check that the run may go into ``out``; the wall time [s] stored there so far.

    Raises:
        ValueError: for a 0.1.0 store, a store with episodes without ``resume``, or with
            episodes of a different configuration.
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
    stored_wall = float(stored.get("wall_time_s", 0.0))
    for key in store.RUN_KEYS:  # any number of workers may go on with a run
        stored.pop(key, None)
    if count and not resume:
        raise ValueError(
            f"{out} already holds {count} episodes: pass resume=True (--resume) to "
            "continue that run, or choose another output directory"
        )
    if count and stored != requested:  # an empty store (a run that failed to start) is free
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
    engine: str,
) -> Iterator[list[dict[str, Any]]]:
    data = config.as_dict()
    run = uuid.uuid4().hex
    if engine == "single":
        chunks = _chunks(todo, CHUNK)
    else:
        chunks = _condition_chunks(todo, CHUNK)
    if backend == "ray":
        yield from _execute_on_ray(data, chunks, workers, ray_address, run, engine)
    elif workers == 1:
        for chunk in chunks:
            yield run_chunk(data, chunk, run, engine)
    else:
        with concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, initializer=_die_with_parent
        ) as pool:
            yield from _bounded(
                lambda chunk: pool.submit(run_chunk, data, chunk, run, engine), chunks, 2 * workers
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
    engine: str,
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
            pending.append(remote.remote(data, chunk, run, engine))
            if len(pending) >= 2 * workers:
                finished, pending = ray.wait(pending, num_returns=1)
                yield from ray.get(finished)
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            yield from ray.get(finished)
    finally:
        if started_here:
            ray.shutdown()
