"""The paper's baseline experiment: the grid x the controllers x replicates, in parallel.

Every episode is a task ``(controller, d_front, speed, replicate)``. Its pedestrian draws
(tau_gap, v0) come from a generator seeded by ``(seed, d_front, speed, replicate)``
alone, so they are the same for every controller (common random numbers) and the results
do not depend on the number of workers, the backend or the order of execution. Tasks run
in chunks: in this process (one worker), in a process pool, or on Ray; each finished
chunk is written to the store in one transaction, so an interrupted run resumes with
exactly the missing episodes. An exception in an episode (a broken plugin, say) is
recorded with the episode and the run goes on.
"""

from __future__ import annotations

import concurrent.futures
import ctypes
import ctypes.util
import dataclasses
import math
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vpi_marl import __version__
from vpi_marl.experiments import store
from vpi_marl.params import Params, make_params
from vpi_marl.registry import resolve, takes_actions
from vpi_marl.scenario import sample_scenario
from vpi_marl.simulation import Simulation, build_layers

BACKENDS = ("process", "ray")
PR_SET_PDEATHSIG = 1  # prctl option: the signal a process gets when its parent dies
#: Episodes per task chunk: large enough to amortise the dispatch, small enough to keep
#: the losses of a kill and the memory in flight small.
CHUNK = 60


@dataclass(frozen=True)
class ExperimentConfig:
    """What to run. ``d_fronts`` / ``speeds`` default to the preset's grid."""

    preset: str = "paper"
    episodes: int = 200
    d_fronts: tuple[float, ...] = ()
    speeds: tuple[float, ...] = ()
    controllers: tuple[str, ...] = ("vkc", "oac", "mpc")
    predictor: str = "constant_velocity"
    seed: int = 0
    overrides: dict[str, Any] = field(default_factory=dict)
    #: Conditions driven by trained policies, run next to ``controllers`` on the same
    #: draws: name -> ``{"vehicle_policy": path, "pedestrian_policy": path, "vehicle":
    #: controller}`` (at least one policy; ``vehicle`` is the built-in controller used
    #: when there is no vehicle policy, "oac" by default). See :mod:`vpi_marl.policies`.
    learned: dict[str, dict[str, str]] = field(default_factory=dict)

    def conditions(self) -> tuple[str, ...]:
        """Every condition of the run: the controllers, then the learned conditions."""
        return (*self.controllers, *self.learned)

    def params(self) -> Params:
        """The resolved parameters (preset + overrides)."""
        return make_params(self.preset, **self.overrides)

    def resolved(self) -> ExperimentConfig:
        """This configuration with the grid filled in and every name checked.

        Raises:
            ValueError: for an unknown preset, parameter, controller or predictor, or an
                empty grid.
        """
        params = self.params()
        if self.episodes < 1:
            raise ValueError(f"episodes = {self.episodes!r}: must be >= 1")
        if not self.controllers:
            raise ValueError("controllers is empty: name at least one vehicle controller")
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError(f"controllers = {list(self.controllers)}: a name is repeated")
        if self.seed < 0:
            raise ValueError(f"seed = {self.seed!r}: must be >= 0")
        for controller in self.controllers:
            if takes_actions("vehicle", controller):
                raise ValueError(
                    f"controllers: {controller!r} takes RL actions; the experiment needs "
                    "built-in controllers"
                )
        resolve("predictor", self.predictor)
        self._check_learned(params)
        d_fronts = tuple(float(d) for d in self.d_fronts) or params.d_front_grid
        speeds = tuple(float(s) for s in self.speeds) or params.speed_grid
        for name, values in (("d_fronts", d_fronts), ("speeds", speeds)):
            if not all(math.isfinite(v) and v >= 0.0 for v in values):
                raise ValueError(f"{name} = {values!r}: expected finite numbers >= 0")
            if len({round(v * 1000) for v in values}) != len(values):
                raise ValueError(f"{name} = {values!r}: values must differ by >= 1e-3")
        if not all(params.v_min <= s <= params.v_max for s in speeds):
            raise ValueError(f"speeds = {speeds!r}: must lie in [v_min, v_max]")
        return dataclasses.replace(self, d_fronts=d_fronts, speeds=speeds)

    def _check_learned(self, params: Params) -> None:
        from vpi_marl.policies import policy_layers

        for name, spec in self.learned.items():
            if name in self.controllers:
                raise ValueError(f"learned condition {name!r}: the name is also a controller")
            policy_layers(params, spec, self.predictor)  # loads and checks the policies

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form, stored with the results (with the package version).

        ``learned`` is stored only when there are learned conditions, so the stores of
        runs without them keep the same configuration.
        """
        learned = {"learned": self.learned} if self.learned else {}
        return {
            "version": __version__,
            "preset": self.preset,
            "episodes": self.episodes,
            "d_fronts": list(self.d_fronts),
            "speeds": list(self.speeds),
            "controllers": list(self.controllers),
            "predictor": self.predictor,
            "seed": self.seed,
            "overrides": self.overrides,
            **learned,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ExperimentConfig:
        """Inverse of :meth:`as_dict`."""
        if data.get("version", __version__) != __version__:
            raise ValueError(
                f"the run was made with vpi_marl {data['version']}, this is {__version__}: "
                "its metrics may differ; start a new run directory"
            )
        return cls(
            preset=data["preset"],
            episodes=int(data["episodes"]),
            d_fronts=tuple(data["d_fronts"]),
            speeds=tuple(data["speeds"]),
            controllers=tuple(data["controllers"]),
            predictor=data["predictor"],
            seed=int(data["seed"]),
            overrides=dict(data["overrides"]),
            learned={name: dict(spec) for name, spec in data.get("learned", {}).items()},
        )


Task = tuple[str, float, float, int]  # (controller, d_front, speed, replicate)


def tasks(config: ExperimentConfig) -> Iterator[Task]:
    """Every episode of a resolved configuration, replicate-major."""
    for replicate in range(config.episodes):
        for d_front in config.d_fronts:
            for speed in config.speeds:
                for controller in config.conditions():
                    yield controller, d_front, speed, replicate


def scenario_seed(
    seed: int, d_front: float, speed: float, replicate: int
) -> np.random.SeedSequence:
    """The seed of one replicate of one condition (the same for every controller)."""
    return np.random.SeedSequence([seed, round(d_front * 1000), round(speed * 1000), replicate])


# -- the work of one worker ---------------------------------------------------------------
_simulations: dict[tuple[Any, ...], Simulation] = {}


def _simulation(config: ExperimentConfig, params: Params, controller: str) -> Simulation:
    """This worker's simulation for ``controller`` (or learned condition), built once."""
    spec = config.learned.get(controller)
    key = (
        config.preset,
        repr(sorted(config.overrides.items())),
        controller,
        config.predictor,
        repr(sorted(spec.items())) if spec else None,
    )
    sim = _simulations.get(key)
    if sim is None:
        if spec:
            from vpi_marl.policies import policy_layers

            layers = policy_layers(params, spec, config.predictor)
        else:
            layers = build_layers(
                params, pedestrian="social_force", vehicle=controller, predictor=config.predictor
            )
        sim = _simulations[key] = Simulation(params, layers)
    return sim


def run_episode_task(config: ExperimentConfig, params: Params, task: Task) -> dict[str, Any]:
    """One episode as a store row; an exception is recorded in ``error``."""
    controller, d_front, speed, replicate = task
    row: dict[str, Any] = {
        "controller": controller,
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
        sim = _simulation(config, params, controller)
        sim.reset(scenario, rng)
        sim.run()
        metrics = sim.metrics()
    except (Exception, SystemExit) as error:  # recorded, and the run goes on
        row["error"] = f"{type(error).__name__}: {error}"
        return row
    for name in store.COLUMN_NAMES:
        if name in metrics and name not in row:
            row[name] = metrics[name]
    row["collided"] = int(metrics["collided"])
    row.setdefault("mpc_infeasible_steps", 0)
    return row


def run_chunk(config_data: dict[str, Any], chunk: Sequence[Task]) -> list[dict[str, Any]]:
    """Run a chunk of tasks (in a worker process, a Ray task or this process)."""
    config = ExperimentConfig.from_dict(config_data)
    params = config.params()
    return [run_episode_task(config, params, task) for task in chunk]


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
    if workers < 1:
        raise ValueError(f"workers = {workers!r}: must be >= 1")
    connection = store.connect(out)
    try:
        stored = store.load_config(connection)
        stored_wall = float(stored.pop("wall_time_s", 0.0))
        if retry_failed:
            store.delete_failed(connection)
        done = store.done_keys(connection)
        if done and not resume:
            raise ValueError(
                f"{out} already holds {len(done)} episodes: pass resume=True (--resume) to "
                "continue that run, or choose another output directory"
            )
        requested = config.as_dict()
        if stored and stored != requested:
            differences = "; ".join(
                f"{key}: stored {stored.get(key)!r}, requested {requested.get(key)!r}"
                for key in sorted(stored.keys() | requested.keys())
                if stored.get(key) != requested.get(key)
            )
            raise ValueError(
                f"{out} holds a different configuration ({differences}): "
                "choose another output directory"
            )
        store.save_config(connection, config.as_dict())
        total = config.episodes * len(config.d_fronts) * len(config.speeds)
        total *= len(config.conditions())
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


def _execute(
    config: ExperimentConfig,
    todo: Iterator[Task],
    workers: int,
    backend: str,
    ray_address: str | None,
) -> Iterator[list[dict[str, Any]]]:
    data = config.as_dict()
    chunks = _chunks(todo, CHUNK)
    if backend == "ray":
        yield from _execute_on_ray(data, chunks, workers, ray_address)
    elif workers == 1:
        for chunk in chunks:
            yield run_chunk(data, chunk)
    else:
        with concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, initializer=_die_with_parent
        ) as pool:
            yield from _bounded(
                lambda chunk: pool.submit(run_chunk, data, chunk), chunks, 2 * workers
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
            pending.append(remote.remote(data, chunk))
            if len(pending) >= 2 * workers:
                finished, pending = ray.wait(pending, num_returns=1)
                yield from ray.get(finished)
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            yield from ray.get(finished)
    finally:
        if started_here:
            ray.shutdown()
