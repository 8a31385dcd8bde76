"""The simulation core: the layers of a scenario, the step loop, percepts and seeding."""

import types

import numpy as np
import pytest

from vpi_marl import crossing_v0, hookimpl, plugins
from vpi_marl.kinds import DEFAULT_LAYERS, KIND_NAMES
from vpi_marl.layers.constant_velocity import ConstantVelocityPredictor
from vpi_marl.params import make_params
from vpi_marl.phases import Phase
from vpi_marl.scenario import QUALITATIVE_SCENARIO, Scenario, sample_scenario
from vpi_marl.simulation import Simulation, build_layers

PAPER = Scenario(**QUALITATIVE_SCENARIO)


def test_build_layers_fills_every_kind_with_its_default():
    layers = build_layers(make_params())
    assert layers.names == DEFAULT_LAYERS
    assert list(layers.specs) == list(KIND_NAMES)
    for kind in KIND_NAMES:
        assert getattr(layers, kind) is layers.built[kind]
    with pytest.raises(AttributeError, match="no layer kind 'cyclist'"):
        _ = layers.cyclist


def test_build_layers_takes_specs_with_settings():
    layers = build_layers(make_params(), predictor={"type": "kalman", "sigma_a": 0.5})
    assert layers.predictor.accel_std == 0.5
    assert layers.names["predictor"] == "kalman(sigma_a=0.5)"
    with pytest.raises(ValueError, match=r"unknown layer kind\(s\) \['cyclist'\]"):
        build_layers(make_params(), cyclist="bike")


def test_learned_layers_are_grouped_by_role_in_kind_order():
    layers = build_layers(
        make_params(), vehicle="learned", predictor="learned", gap_estimator="learned"
    )
    learned = layers.learned()
    assert list(learned) == ["pedestrian", "vehicle"]
    assert list(learned["pedestrian"]) == ["gap_estimator"]
    assert list(learned["vehicle"]) == ["predictor", "vehicle"]
    assert list(layers.learned()) == ["pedestrian", "vehicle"]
    assert build_layers(make_params()).learned() == {}


def test_run_is_the_step_loop_to_the_end_of_the_episode():
    params = make_params("paper", time_limit=3.0)
    scenario = sample_scenario(params, np.random.default_rng(0), QUALITATIVE_SCENARIO)
    by_hand = Simulation(params, build_layers(params, vehicle="vkc"), record=True)
    by_hand.reset(scenario, np.random.default_rng(0))
    for _ in range(params.n_steps):
        if by_hand.step():
            break
    sim = Simulation(params, build_layers(params, vehicle="vkc"), record=True)
    sim.reset(scenario, np.random.default_rng(0))
    seen = []
    assert sim.run(lambda s: seen.append(s.world.k)) is by_hand.collided
    assert sim.trajectory == by_hand.trajectory and sim.metrics() == by_hand.metrics()
    assert len(seen) == sim.stats.steps and seen[0] == 1
    assert sim.run() is sim.collided and sim.stats.steps == len(seen)  # nothing left to run


def test_run_stops_at_the_collision_step():
    params = make_params("reference")
    options = {"d_front": 21.5, "vehicle_speed": 8.0, "gap_threshold": 1.0}
    options["ped_desired_speed"] = 1.3  # VKC collides (the golden episode)
    scenario = sample_scenario(params, np.random.default_rng(0), options)
    sim = Simulation(params, build_layers(params, vehicle="vkc"))
    sim.reset(scenario)
    calls = []
    assert sim.run(calls.append) is True
    assert sim.collided and len(calls) == sim.stats.steps == sim.stats.moves + 1


def test_percepts_follow_the_world_after_every_step():
    params = make_params()
    sim = Simulation(params, build_layers(params, vehicle="vkc"))
    sim.reset(PAPER)
    for _ in range(30):
        sim.step()
        w, ped, veh = sim.world, sim.pedestrian_percept, sim.vehicle_percept
        assert (ped.t, ped.x, ped.y, ped.vx, ped.vy) == (w.t, w.ped_x, w.ped_y, w.ped_vx, w.ped_vy)
        assert (ped.desired_speed, ped.gap_threshold) == (1.59, 4.27)
        assert ped.vehicle.box() == pytest.approx(w.vehicle_box())
        assert (ped.vehicle.speed, ped.vehicle.accel) == (w.veh_v, w.veh_u)
        assert (veh.t, veh.s, veh.v, veh.u) == (w.t, w.veh_s, w.veh_v, w.veh_u)
        assert veh.front == pytest.approx(w.vehicle_front) and veh.desired_speed == 10.0
        track = veh.pedestrian
        assert (track.x, track.y, track.vx, track.vy) == (w.ped_x, w.ped_y, w.ped_vx, w.ped_vy)
        assert track.observed().shape == (w.k + 1, 4)
        assert sim.gap == ped.vehicle.gap


def test_status_is_the_core_rule_for_who_is_done():
    params = make_params()
    sim = Simulation(params, build_layers(params, vehicle="vkc"))
    sim.reset(Scenario(d_front=11.5, vehicle_speed=10.0, gap_threshold=1.0, ped_desired_speed=1.4))
    assert sim.status() == (Phase.APPROACH, False, False)
    statuses = [sim.status() for _ in range(100) if not sim.step()]
    phases = [phase for phase, _, _ in statuses]
    assert phases[-1] is Phase.FINISH and statuses[-1][1]
    assert all(done == (phase is Phase.FINISH) for phase, done, _ in statuses)
    w = sim.world
    assert statuses[-1][2] == (w.veh_s - 1.0 > w.ped_x + 0.27)


class _ReportingPredictor(ConstantVelocityPredictor):
    """A predictor reporting one metric, ``{name: 1.0}``."""

    def __init__(self, params, name):
        super().__init__(params)
        self.name = name

    def episode_metrics(self):
        return {self.name: 1.0}


def _reporting_simulation(name):
    params = make_params()
    predictor = _ReportingPredictor(params, name)
    sim = Simulation(
        params, build_layers(params).replaced({"predictor": "odd"}, predictor=predictor)
    )
    sim.reset(PAPER)
    return sim


@pytest.mark.parametrize("name", ["collided", "mean_speed", "vehicle_layer"])
def test_a_layer_reported_metric_may_not_replace_a_core_metric_or_label(name):
    sim = _reporting_simulation(name)
    match = f"predictor 'odd' reports the metric '{name}'"
    with pytest.raises(ValueError, match=match):
        sim.metrics()
    with pytest.raises(ValueError, match=match):
        sim.layer_metrics(crossing_v0.INFO_NAMES)


def test_the_env_refuses_a_layer_metric_named_like_its_infos():
    sim = _reporting_simulation("gap")
    assert sim.layer_metrics() == {"gap": 1.0}
    with pytest.raises(ValueError, match="reports the metric 'gap'"):
        sim.layer_metrics(crossing_v0.INFO_NAMES)


class _BareGap:
    """The 0.1 gap estimator contract: a bare float."""

    def __init__(self, params):
        pass

    def reset(self):
        pass

    def estimate(self, world):
        return 3.0


class _StringPhase:
    """The 0.1 pedestrian contract: a string state."""

    phase = "approach"

    def __init__(self, params):
        pass

    def reset(self, percept):
        pass

    def force(self, percept):
        return 0.0, 0.0


def test_an_old_style_gap_estimator_or_phase_is_a_clear_error():
    params = make_params()
    layers = build_layers(params).replaced(
        {"gap_estimator": "bare"}, gap_estimator=_BareGap(params)
    )
    with pytest.raises(TypeError, match=r"gap_estimator 'bare' returned 3\.0; expected a vpi"):
        Simulation(params, layers).reset(PAPER)
    layers = build_layers(params).replaced({"pedestrian": "old"}, pedestrian=_StringPhase(params))
    with pytest.raises(TypeError, match="pedestrian 'old' reports the phase 'approach'"):
        Simulation(params, layers).reset(PAPER)


class NoisyGap:
    """A stochastic gap estimator: eq. 1 plus Gaussian noise from the host's generator."""

    def __init__(self, params):
        from vpi_marl.layers.time_gap import TimeGapEstimator

        self.exact = TimeGapEstimator(params)
        self.rng = None

    def reseed(self, rng):
        self.rng = rng

    def reset(self):
        pass

    def estimate(self, world):
        estimate = self.exact.estimate(world)
        return estimate._replace(gap=estimate.gap + self.rng.normal(0.0, 1.0))


@hookimpl
def register_gap_estimators(register):
    register("test_noisy_gap", NoisyGap)


@pytest.fixture
def noisy_gap():
    name = plugins.register_plugin(
        types.SimpleNamespace(register_gap_estimators=register_gap_estimators), name="noisy_gap"
    )
    try:
        yield "test_noisy_gap"
    finally:
        plugins.unregister_plugin(name)


def test_stochastic_layers_are_seeded_from_the_episode_generator(noisy_gap):
    from vpi_marl import run_episode

    def episode(seed):  # the scenario fixed: the seed changes only the noise
        options = dict(QUALITATIVE_SCENARIO)
        return run_episode(gap_estimator=noisy_gap, seed=seed, options=options, record=True)

    assert episode(3).trajectory == episode(3).trajectory
    assert [r["gap"] for r in episode(3).trajectory] != [r["gap"] for r in episode(4).trajectory]
    plain = run_episode(seed=3, options=dict(QUALITATIVE_SCENARIO), record=True).trajectory
    assert episode(4).trajectory[0]["gap"] != plain[0]["gap"]  # the noise is there
    params = make_params()
    sim = Simulation(params, build_layers(params, gap_estimator=noisy_gap))
    with pytest.raises(ValueError, match=r"the gap_estimator layer\(s\) draw random numbers"):
        sim.reset(PAPER)


def test_deterministic_layers_draw_nothing_from_the_episode_generator():
    params = make_params()
    sim = Simulation(params, build_layers(params))
    rng = np.random.default_rng(5)
    sim.reset(PAPER, rng)
    assert rng.random() == np.random.default_rng(5).random()


def test_an_action_driven_gap_estimator_decides_the_step_it_is_given_in():
    params = make_params()
    layers = build_layers(params, gap_estimator="learned")
    sim = Simulation(params, layers)
    sim.reset(PAPER)
    while sim.phase is not Phase.WAIT:
        layers.gap_estimator.set_action([-100.0])  # never accepted
        sim.step()
    layers.gap_estimator.set_action([100.0])
    sim.step()  # the pedestrian judges this step's gap, not the last one's
    assert sim.phase is Phase.CROSS
    assert sim.stats.accepted_gap == 100.0


def test_an_action_driven_predictor_decides_the_step_it_is_given_in():
    params = make_params()
    layers = build_layers(params, predictor="learned")
    sim = Simulation(params, layers)
    sim.reset(PAPER)  # 16.5 m ahead at 10 m/s; the pedestrian is still on the sidewalk
    free = np.zeros((15, 4))
    free[:, 1] = -5.0  # predicted well off the road: OAC keeps its speed
    layers.predictor.set_action(free.tolist())
    sim.step()
    u_first = sim.world.veh_u
    assert u_first >= 0.0
    in_lane = np.zeros((15, 4))
    in_lane[:, 1] = 1.6 - sim.vehicle_percept.pedestrian.y  # relative: the lane's centre
    layers.predictor.set_action(in_lane.tolist())
    sim.step()  # OAC brakes on this step's prediction, as hard as the rate limit allows
    assert sim.world.veh_u == pytest.approx(u_first - 5.0 * 0.1)
