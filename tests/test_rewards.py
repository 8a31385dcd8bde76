"""The default rewards: safety (shared), efficiency and smoothness, each about 1 at its scale.

Hand-computed with the paper's parameters: dt = 0.1 s, a_p,max = 5 m/s^2 (a speed change
of 0.5 m/s in a step is 1), u_max = 7 m/s^2, du_max = 5 m/s^3 (a command change of
0.5 m/s^2 in a step is 1), R_p = 0.27 m, d_safe = 3 m, W_lane = 3.2 m, destination y = 10.
"""

import dataclasses
import math
import types

import numpy as np
import pytest

from tests.helpers import close, make_world
from vpi_marl.params import make_params
from vpi_marl.rewards import CrossingRewards

FAR = 50.0  # [m] centre to contour: no proximity penalty


def _sim(distance=FAR, collided=False, params=None, **world):
    """What the rewards read of a simulation: a walking pedestrian, a cruising vehicle."""
    params = params or make_params()
    state = {"ped_y": -2.0, "ped_vy": 1.4, "ped_desired_speed": 1.4}
    state |= {"veh_v": 8.0, "veh_desired_speed": 8.0, "veh_s": -25.0}
    state |= world
    return types.SimpleNamespace(
        world=make_world(params, **state), params=params, distance=distance, collided=collided
    )


def _started(sim, **rewards):
    reward = CrossingRewards(**rewards)
    reward.reset(sim)
    return reward


def test_the_documented_defaults():
    assert dataclasses.asdict(CrossingRewards()) == {
        "collision": 100.0,
        "proximity": 1.0,
        "progress": 0.1,
        "ped_accel": 0.01,
        "speed": 0.1,
        "overspeed": 0.0,
        "accel": 0.01,
        "jerk": 0.01,
    }
    # a collision costs ten times a vehicle standing still for a whole episode
    standing = _sim(veh_v=0.0)
    reward = _started(standing)
    episode = sum(reward(standing)[1] for _ in range(make_params().n_steps))
    assert episode == pytest.approx(-10.0) and CrossingRewards().collision == 100.0


@pytest.mark.parametrize("value", [-0.1, math.nan, math.inf])
def test_a_negative_or_non_finite_weight_is_refused_by_name(value):
    with pytest.raises(ValueError, match=r"CrossingRewards\.jerk = .*: must be finite and >= 0"):
        CrossingRewards(jerk=value)


def test_walking_v0_dt_toward_the_destination_earns_progress_and_nothing_else():
    sim = _sim()
    reward = _started(sim)
    sim.world.ped_y += 0.14  # v0 dt
    assert reward(sim) == close((0.1, 0.0))
    sim.world.ped_y -= 0.28  # two steps' worth away from it
    assert reward(sim) == close((-0.2, 0.0))
    sim.world.ped_y += 0.07  # the progress is measured from the previous step
    assert reward(sim)[0] == close(0.05)


def test_progress_is_normalised_by_the_episodes_desired_speed():
    slow = _sim(ped_desired_speed=0.7)
    reward = _started(slow)
    slow.world.ped_y += 0.14  # twice v0 dt
    assert reward(slow)[0] == close(0.2)


def test_the_pedestrian_pays_for_a_change_of_velocity_squared():
    sim = _sim()
    reward = _started(sim)
    sim.world.ped_vx, sim.world.ped_vy = 0.3, 1.4 + 0.4  # |dv| = 0.5 m/s = a_p,max dt
    assert reward(sim) == close((-0.01, 0.0))
    assert reward(sim) == close((0.0, 0.0))  # the same velocity again: no change
    sim.world.ped_vx = -0.7  # |dv| = 1.0: twice the scale, four times the cost
    assert reward(sim)[0] == close(-0.04)


def test_the_vehicle_pays_for_speed_error_command_and_command_change():
    sim = _sim(veh_v=4.0)  # half its desired 8 m/s
    reward = _started(sim)
    assert reward(sim)[1] == close(-0.1 * 0.25)
    sim.world.veh_v = 8.0
    sim.world.veh_u = 3.5  # u = u_max / 2, du = 3.5 m/s^2 in one step = 7 times du_max dt
    assert reward(sim)[1] == close(-0.01 * 0.25 - 0.01 * 49.0)
    assert reward(sim)[1] == close(-0.01 * 0.25)  # held: the jerk term is gone
    sim.world.veh_u = -7.0  # braking at u_min: the same scale as u_max
    assert reward(sim)[1] == close(-0.01 - 0.01 * 21.0**2)


def test_a_collision_costs_both_roles_the_collision_penalty():
    sim = _sim(collided=True)
    reward = _started(sim, collision=40.0)
    assert reward(sim) == close((-40.0, -40.0))


@pytest.mark.parametrize(
    ("ped_y", "clearance", "penalty"),
    [
        (1.0, 1.5, 0.5),  # in the lane, half of d_safe: 1 - 1.5 / 3
        (-0.2, 2.4, 0.2),  # the body (R_p = 0.27) already overlaps the lane
        (3.4, 0.3, 0.9),  # the body still overlaps the lane's far edge (3.2 + 0.27)
        (1.0, -0.27, 1.0),  # centre on the contour: capped at the proximity weight
        (1.0, 3.0, 0.0),  # at d_safe: nothing
        (-0.5, 0.5, 0.0),  # waiting at the kerb: nothing, however close
        (3.5, 0.5, 0.0),  # the body has left the lane
    ],
)
def test_the_proximity_penalty_is_shared_and_only_in_the_lane_within_d_safe(
    ped_y, clearance, penalty
):
    sim = _sim(distance=0.27 + clearance, ped_y=ped_y, ped_vy=0.0)
    reward = _started(sim)
    assert reward(sim) == close((-penalty, -penalty))


def test_no_proximity_penalty_when_d_safe_is_zero():
    sim = _sim(distance=0.27, ped_y=1.0, ped_vy=0.0, params=make_params(d_safe=0.0))
    assert _started(sim)(sim) == close((0.0, 0.0))


def test_reset_starts_the_new_episode_from_its_own_state():
    used = _sim()
    reward = _started(used)
    used.world.ped_y, used.world.ped_vx, used.world.veh_u = 3.0, 1.0, 5.0
    reward(used)
    fresh = _sim(ped_y=-1.0, ped_desired_speed=2.0, veh_v=6.0, veh_desired_speed=6.0)
    reward.reset(fresh)
    fresh.world.ped_y += 0.2  # v0 dt of the new episode
    assert reward(fresh) == close((0.1, 0.0))


def test_a_slow_vehicle_at_its_desired_speed_pays_no_speed_cost():
    sim = _sim(veh_v=0.5, veh_desired_speed=0.5)
    assert _started(sim)(sim)[1] == close(0.0)


@pytest.mark.parametrize(("v0", "v", "cost"), [(0.0, 1.0, 1.0), (0.5, 0.0, 0.25), (1.0, 0.0, 1.0)])
def test_below_1_m_s_the_speed_error_is_in_m_s(v0, v, cost):
    sim = _sim(veh_v=v, veh_desired_speed=v0)
    assert _started(sim, speed=1.0, accel=0.0, jerk=0.0)(sim)[1] == close(-cost)


# (v0, v, vehicle reward with overspeed 2 and the other weights at their defaults)
OVERSPEED = [
    (8.0, 10.0, -0.1 * 0.25**2 - 2.0 * 0.25**2),  # 25 % too fast: both terms
    (8.0, 6.0, -0.1 * 0.25**2),  # 25 % too slow: the speed term only
    (8.0, 8.0, 0.0),  # at the desired speed: nothing
    (0.5, 1.0, -0.1 * 0.5**2 - 2.0 * 0.5**2),  # below 1 m/s in m/s: 0.5 m/s too fast
]


@pytest.mark.parametrize(("v0", "v", "reward"), OVERSPEED)
def test_overspeed_charges_only_the_speed_above_the_desired_one(v0, v, reward):
    sim = _sim(veh_v=v, veh_desired_speed=v0)
    assert _started(sim, overspeed=2.0)(sim)[1] == close(reward)
    assert _started(sim)(sim)[1] == close(-0.1 * (v0 - v) ** 2 / max(v0, 1.0) ** 2)


def test_overspeed_on_arrays_equals_it_on_floats():
    """The batched env calls the same step with one row per episode."""
    rewards, params = CrossingRewards(overspeed=2.0), make_params()
    sims = [_sim(veh_v=v, veh_desired_speed=v0) for v0, v, _ in OVERSPEED]
    names = ("ped_x", "ped_y", "ped_vx", "ped_vy", "ped_desired_speed")
    names += ("veh_v", "veh_u", "veh_desired_speed")
    world = types.SimpleNamespace(
        **{name: np.array([getattr(sim.world, name) for sim in sims]) for name in names}
    )
    memory = rewards.initial(world, params)
    distance, collided = np.full(len(sims), FAR), np.zeros(len(sims), dtype=bool)
    _, r_veh, _ = rewards.step(world, params, distance, collided, memory)
    floats = [_started(sim, overspeed=2.0)(sim)[1] for sim in sims]
    assert r_veh.tolist() == floats
    assert r_veh == close([reward for *_, reward in OVERSPEED])
