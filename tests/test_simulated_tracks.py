"""Simulated episodes as VCI tracks: resampled states, determinism, the layout, errors."""

import numpy as np
import pytest

from vpi_marl import run_episode, simulated_tracks, vci
from vpi_marl.params import PRESETS


def test_at_the_simulators_rate_the_tracks_are_its_states():
    tracks = simulated_tracks.simulate(episodes=2, seed=3, fps=10.0)
    params = PRESETS["paper"]
    for clip, metrics in zip(tracks.dataset.clips, tracks.metrics, strict=True):
        # the same episode again, from its own seed, recorded
        steps = run_episode(
            seed=metrics["seed"], options={"vehicle_speed": metrics["vehicle_speed"]}, record=True
        ).trajectory
        (ped,), (veh,) = clip.pedestrians, clip.vehicles
        assert ped.states[0] == pytest.approx([0.0, -2.0, 0.0, metrics["ped_desired_speed"]])
        assert ped.states[1 : len(ped.frames)] == pytest.approx(
            np.array([s["ped"] for s in steps[: len(ped.frames) - 1]])
        )
        centre = 0.5 * params.vehicle_length - params.rear_overhang
        assert veh.states[1:, 0] == pytest.approx([s["veh"][0] + centre for s in steps])
        assert veh.states[1:, 3] == pytest.approx([s["veh"][1] for s in steps])
        assert np.all(veh.states[:, 1] == params.lane_centre_y)
        assert np.all(veh.states[:, 2] == 0.0)
        assert veh.states[0, 0] == pytest.approx(-metrics["d_front"] - 0.5 * params.vehicle_length)


def test_resampled_tracks_interpolate_the_states_at_the_frame_times():
    coarse = simulated_tracks.simulate(episodes=1, seed=4, fps=10.0).dataset.clips[0]
    fine = simulated_tracks.simulate(episodes=1, seed=4, fps=23.98).dataset.clips[0]
    t_coarse = (coarse.vehicles[0].frames - 1) / 10.0
    t_fine = (fine.vehicles[0].frames - 1) / 23.98
    assert t_fine[-1] <= t_coarse[-1] < t_fine[-1] + 1 / 23.98
    for column in range(4):
        assert fine.vehicles[0].states[:, column] == pytest.approx(
            np.interp(t_fine, t_coarse, coarse.vehicles[0].states[:, column])
        )


def test_the_pedestrians_track_ends_once_it_has_crossed_the_road():
    tracks = simulated_tracks.simulate(episodes=4, seed=5)
    far = PRESETS["paper"].road_width
    for clip in tracks.dataset.clips:
        y = clip.pedestrians[0].states[:, 1]
        crossed = np.flatnonzero(y >= far)
        if len(crossed):
            assert crossed.tolist() == [len(y) - 1]
        else:
            assert len(y) == len(clip.vehicles[0].frames)


def test_the_same_seed_gives_the_same_tracks_and_the_speeds_come_from_the_list():
    first = simulated_tracks.simulate(episodes=6, seed=7, vehicle_speeds=[2.0, 3.5])
    again = simulated_tracks.simulate(episodes=6, seed=7, vehicle_speeds=[2.0, 3.5])
    other = simulated_tracks.simulate(episodes=6, seed=8, vehicle_speeds=[2.0, 3.5])
    assert first.metrics == again.metrics != other.metrics
    for a, b in zip(first.dataset.clips, again.dataset.clips, strict=True):
        assert np.array_equal(a.pedestrians[0].states, b.pedestrians[0].states)
    assert {m["vehicle_speed"] for m in first.metrics} <= {2.0, 3.5}
    assert [c.name for c in first.dataset.clips] == [f"intersection_00{k}" for k in range(1, 7)]


def test_written_tracks_read_back_as_a_dut_clone(tmp_path):
    tracks = simulated_tracks.simulate(episodes=3, seed=9, time_limit=12.0)
    files = simulated_tracks.write(tmp_path, tracks)
    assert len(files) == 6
    read = vci.read_dataset("dut", tmp_path)
    assert read.fps == tracks.dataset.fps == vci.LAYOUTS["dut"].fps
    for a, b in zip(read.clips, tracks.dataset.clips, strict=True):
        assert (a.name, a.scene) == (b.name, "crosswalk")
        assert np.array_equal(a.vehicles[0].states, b.vehicles[0].states)
        assert np.array_equal(a.pedestrians[0].frames, b.pedestrians[0].frames)
    assert len(read.clips[0].vehicles[0].frames) == int(12.0 * read.fps) + 1


def test_the_known_road_is_the_vehicles_lane():
    road = simulated_tracks.simulated_road(PRESETS["paper"])
    assert (road.origin, road.direction, road.half_width, road.crossing) == (
        (0.0, 1.6),
        (1.0, 0.0),
        1.6,
        0.0,
    )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"episodes": 0}, r"episodes = 0: expected an integer >= 1"),
        ({"episodes": 2.0}, r"episodes = 2.0: expected an integer >= 1"),
        ({"episodes": 1, "fps": 0.0}, r"fps = 0.0: expected a frame rate > 0"),
        ({"episodes": 1, "vehicle_speeds": []}, r"vehicle_speeds = \[\]: expected at least one"),
        ({"episodes": 1, "vehicle_speeds": [2.0, 30.0]}, r"30.0 lies outside \[v_min, v_max\]"),
        ({"episodes": 1, "time_limit": -1.0}, r"time_limit"),
        ({"episodes": 1, "seed": -1}, r"seed = -1: expected an integer >= 0"),
        ({"episodes": 1, "seed": 1.5}, r"seed = 1.5: expected an integer >= 0"),
        ({"episodes": 1, "seed": True}, r"seed = True: expected an integer >= 0"),
    ],
)
def test_bad_input_is_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        simulated_tracks.simulate(**{"seed": 0, **kwargs})
