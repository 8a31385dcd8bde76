"""Crossing statistics on tracks built by hand (exact answers) and on simulated tracks."""

import math
from dataclasses import replace

import numpy as np
import pytest

from vpi_marl import crossings, run_episode, simulated_tracks
from vpi_marl.crossings import GapDecision, KerbWait, Road
from vpi_marl.vci import Clip, Track

FPS = 10.0
ROAD = Road((0.0, 0.0), (1.0, 0.0), 2.95, 0.0)  # no sample on a threshold


def pedestrian() -> Track:
    """Walks +y at 1 m/s from y = -6.5 for 2.5 s, stands 3 s at y = -4, walks on to y = 6.

    Frame k is at t = (k - 1) / FPS; times in the tests are t, frame times t + 0.1 s.
    """
    t = np.arange(156) / FPS
    y = np.where(t < 2.5, -6.5 + t, np.where(t < 5.5, -4.0, -4 + (t - 5.5)))
    vy = np.where((t >= 2.5) & (t < 5.5), 0.0, 1.0)
    return Track(3, np.arange(156) + 1, np.column_stack([np.zeros_like(t), y, 0 * t, vy]))


def vehicle(track_id: int, x0: float, speed: float, y: float, frames: int = 161) -> Track:
    """Drives along x from x0 at ``speed`` (negative: toward -x) in the lane at ``y``."""
    t = np.arange(frames) / FPS
    psi = 0.0 if speed > 0 else math.pi
    states = np.column_stack([x0 + speed * t, np.full_like(t, y), np.full_like(t, psi)])
    return Track(track_id, np.arange(frames) + 1, np.column_stack([states, abs(speed) + 0 * t]))


def clip() -> Clip:
    """Vehicle 1 passes while the pedestrian waits; vehicle 2 is the gap it takes."""
    vehicles = (vehicle(1, -20.0, 5.0, -1.5), vehicle(2, 60.0, -4.0, 1.5))
    return Clip("intersection_01", "crosswalk", (pedestrian(),), vehicles)


def moved(c: Clip, road: Road, angle: float, shift: tuple[float, float]) -> tuple[Clip, Road]:
    """``c`` and ``road`` turned by ``angle`` about the origin and shifted."""
    rotation = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])

    def points(xy: np.ndarray) -> np.ndarray:
        return xy @ rotation.T + np.array(shift)

    def ped(track: Track) -> Track:
        states = np.column_stack([points(track.states[:, :2]), track.states[:, 2:] @ rotation.T])
        return Track(track.id, track.frames, states)

    def veh(track: Track) -> Track:
        s = track.states
        return Track(
            track.id, track.frames, np.column_stack([points(s[:, :2]), s[:, 2] + angle, s[:, 3]])
        )

    turned = Road(
        tuple(points(np.array([road.origin]))[0]),
        tuple(rotation @ np.array(road.direction)),
        road.half_width,
        road.crossing,
    )
    return replace(
        c, pedestrians=tuple(map(ped, c.pedestrians)), vehicles=tuple(map(veh, c.vehicles))
    ), turned


def test_the_pedestrian_waits_three_seconds_then_crosses():
    (crossing,) = crossings.crossings(clip(), ROAD, FPS)
    assert (crossing.pedestrian, crossing.side) == (3, -1)
    assert crossing.arrival == pytest.approx(0.7)  # t = 0.6 s, past y = -5.95 (3 m out)
    # it stands at 1.05 m from the kerb (farther than DECISION_DISTANCE): it decides as it
    # stops, t = 2.5 s, and goes at its last standing sample, t = 5.4 s
    assert (crossing.decision, crossing.go) == pytest.approx((2.6, 5.5))
    assert crossing.step == pytest.approx(6.7)  # t = 6.6 s, past y = -2.95 (the kerb)
    assert crossings.waiting_times(clip(), ROAD, FPS) == pytest.approx([3.0])


def test_a_vehicle_that_passes_is_a_rejected_gap_the_next_one_the_accepted_gap():
    rejected, accepted = crossings.gap_decisions(clip(), ROAD, FPS)
    # t_gap = (distance to the line - half the vehicle length) / speed, measured when the
    # pedestrian decides (t = 2.5 s, vehicle 1 at x = -7.5) and when it goes (t = 5.4 s,
    # vehicle 2 at x = 38.4), not as it enters the kerb zone or steps onto the road
    assert rejected == GapDecision(
        3, 1, pytest.approx((7.5 - 2.25) / 5), False, pytest.approx(2.6), pytest.approx(5.25)
    )
    assert accepted == GapDecision(
        3, 2, pytest.approx((38.4 - 2.25) / 4), True, pytest.approx(5.5), pytest.approx(36.15)
    )


def test_a_vehicle_that_passes_before_the_pedestrian_decides_offers_no_gap():
    # its front reaches the line at t = 1.55 s, while the pedestrian still walks up
    early = replace(clip(), vehicles=(vehicle(7, -10.0, 5.0, -1.5), clip().vehicles[1]))
    assert [d.vehicle for d in crossings.gap_decisions(early, ROAD, FPS)] == [2]


def test_a_pedestrian_that_waits_and_does_not_cross_rejects_gaps_only():
    track = pedestrian()
    waits = Track(track.id, track.frames[:50], track.states[:50])  # ends at t = 4.9 s
    c = replace(clip(), pedestrians=(waits,))
    assert crossings.crossings(c, ROAD, FPS) == []
    assert crossings.kerb_waits(c, ROAD, FPS) == [
        KerbWait(3, -1, pytest.approx(2.6), pytest.approx(5.0), pytest.approx(2.4))
    ]
    (rejected,) = crossings.gap_decisions(c, ROAD, FPS)
    assert (rejected.vehicle, rejected.accepted) == (1, False)
    assert rejected.gap == pytest.approx((7.5 - 2.25) / 5)
    # walking along the kerb, in the kerb zone but never standing, is not waiting
    t = np.arange(50) / FPS
    walker = Track(3, np.arange(50) + 1, np.column_stack([t - 3, -4 + 0 * t, 1 + 0 * t, 0 * t]))
    along = replace(clip(), pedestrians=(walker,))
    assert crossings.kerb_waits(along, ROAD, FPS) == []
    assert crossings.gap_decisions(along, ROAD, FPS) == []


def test_post_encroachment_times_are_exit_to_entry():
    # vehicle 1 leaves |x| < 2.25 + 0.27 at t = 4.504 s, the pedestrian enters its lane
    # (|y + 1.5| < 1 + 0.27) at 6.73 s; it leaves vehicle 2's at 12.27 s, which enters at 14.37 s
    pets = crossings.post_encroachment_times(clip(), ROAD, FPS)
    assert pets == pytest.approx([6.73 - 4.504, 14.37 - 12.27])


def test_a_pet_longer_than_the_limit_and_an_overlap_are_not_counted():
    later = replace(clip(), vehicles=(vehicle(2, 80.0, -4.0, 1.5, 261),))  # enters at 19.37 s
    assert crossings.post_encroachment_times(later, ROAD, FPS) == pytest.approx([19.37 - 12.27])
    late = replace(clip(), vehicles=(vehicle(2, 100.0, -4.0, 1.5, 261),))  # 12.1 s > MAX_PET
    assert len(crossings.post_encroachment_times(late, ROAD, FPS)) == 0
    together = replace(clip(), vehicles=(vehicle(1, -34.0, 5.0, -1.5),))  # there at 6.3-7.3 s
    assert len(crossings.post_encroachment_times(together, ROAD, FPS)) == 0


def test_the_statistics_do_not_depend_on_the_frame_of_the_tracks():
    turned, road = moved(clip(), ROAD, 2.2, (40.0, -7.0))
    assert crossings.waiting_times(turned, road, FPS) == pytest.approx([3.0])
    assert [(d.vehicle, d.gap) for d in crossings.gap_decisions(turned, road, FPS)] == [
        (1, pytest.approx(1.05)),
        (2, pytest.approx(9.0375)),
    ]
    assert crossings.post_encroachment_times(turned, road, FPS) == pytest.approx([2.226, 2.1])


def test_the_inferred_road_is_the_travelled_way_and_the_crossing():
    road = crossings.infer_road(clip())
    assert road.direction == pytest.approx((1.0, 0.0))
    assert road.coordinates(np.array([[0.0, 0.0]]))[1] == pytest.approx([0.0], abs=1e-9)
    # the lanes' centres at y = -1.5 and 1.5, widened by half a lane each side
    assert road.half_width == pytest.approx(1.5 + crossings.LANE_WIDTH / 2)
    assert road.crossing == pytest.approx(0.0)


@pytest.mark.parametrize("angle", [0.0, 0.7, -2.0])
def test_infer_road_recovers_the_simulators_road_turned_and_shifted(angle):
    tracks = simulated_tracks.simulate(episodes=3, seed=1)
    for c in tracks.dataset.clips:
        turned, known = moved(c, tracks.road, angle, (12.0, 5.0))
        road = crossings.infer_road(turned)
        if np.dot(road.direction, known.direction) < 0:  # the same road, the other way
            road = Road(
                road.origin, tuple(-np.array(road.direction)), road.half_width, -road.crossing
            )
        assert road.direction == pytest.approx(known.direction, abs=1e-9)
        assert road.half_width == pytest.approx(known.half_width)
        s, n = road.coordinates(np.array([known.origin]))
        assert n == pytest.approx([0.0], abs=1e-6)  # the known axis's point is on the axis
        assert s - road.crossing == pytest.approx([known.crossing], abs=0.1)  # and the crossing


def test_a_side_road_with_more_traffic_is_not_taken_for_the_crossed_road():
    along_y = [
        moved(
            Clip("", "", (), (vehicle(10 + i, -30.0, 10.0, 0.0),)), ROAD, math.pi / 2, (30.0, 0.0)
        )[0].vehicles[0]
        for i in range(4)
    ]
    c = replace(clip(), vehicles=(*clip().vehicles, *along_y))  # twice the samples, at x = 30
    assert crossings.infer_road(c).direction == pytest.approx((1.0, 0.0))


def walker(track_id: int, x0: float, y0: float, vx: float, vy: float, frames: int) -> Track:
    """A pedestrian walking at constant velocity from (x0, y0)."""
    t = np.arange(frames) / FPS
    states = np.column_stack([x0 + vx * t, y0 + vy * t, np.full_like(t, vx), np.full_like(t, vy)])
    return Track(track_id, np.arange(frames) + 1, states)


def test_the_straight_piece_of_a_turn_is_not_taken_for_the_road():
    # along +x at y = -1.5, a quarter circle of 8 m to heading +y, then along +y
    path = [(x, -1.5, 0.0) for x in np.arange(-40.0, 0.0, 0.5)]
    path += [
        (8 * math.sin(a), -1.5 + 8 * (1 - math.cos(a)), a)
        for a in np.linspace(0.0, math.pi / 2, 60, endpoint=False)
    ]
    path += [(8.0, y, math.pi / 2) for y in np.arange(6.5, 30.0, 0.5)]
    states = np.array(path)
    turning = Track(1, np.arange(len(path)) + 1, np.column_stack([states, np.full(len(path), 5.0)]))
    # four cross the road near the turn (and the axis of the turn's 33-degree piece);
    # one more crosses only that piece's axis: counted alone, the piece would win
    peds = [walker(i, -3.0 + 0.3 * i, -9.0, 0.0, 1.0, 200) for i in range(4)]
    peds.append(walker(9, -5.0, 1.0, 1.2, 0.0, 100))
    road = crossings.infer_road(Clip("turn", "crosswalk", tuple(peds), (turning,)))
    assert road.direction == pytest.approx((1.0, 0.0), abs=0.05)
    assert road.crossing == pytest.approx(-2.6, abs=0.1)  # the four's median


def test_bad_input_is_named():
    with pytest.raises(ValueError, match=r"direction = \(1.0, 1.0\): expected a unit vector"):
        Road((0.0, 0.0), (1.0, 1.0), 3.0, 0.0)
    with pytest.raises(ValueError, match=r"half_width = 0.0: expected a width > 0"):
        Road((0.0, 0.0), (1.0, 0.0), 0.0, 0.0)
    with pytest.raises(ValueError, match=r"fps = 0: expected a frame rate > 0"):
        crossings.waiting_times(clip(), ROAD, 0)
    parked = replace(clip(), vehicles=(vehicle(1, 0.0, 0.5, -1.5),))
    with pytest.raises(ValueError, match=r"clip 'intersection_01': no vehicle moves faster"):
        crossings.infer_road(parked)
    alone = replace(clip(), pedestrians=())
    with pytest.raises(ValueError, match=r"no pedestrian track crosses a road inferred"):
        crossings.infer_road(alone)


def test_vehicle_speeds_are_the_initial_speeds_of_the_vehicles_through_the_crossing():
    braking = vehicle(3, -20.0, 5.0, -1.5)
    states = braking.states.copy()
    states[:, 3] = np.linspace(6.0, 0.5, len(states))  # its speed column only
    away = vehicle(4, 10.0, 6.0, 1.5)  # starts past the crossing
    side = vehicle(5, -20.0, 8.0, 20.0)  # beside the road
    c = replace(clip(), vehicles=(*clip().vehicles, Track(3, braking.frames, states), away, side))
    assert crossings.vehicle_speeds(c, ROAD) == pytest.approx([5.0, 4.0, 6.0])
    crawling = replace(clip(), vehicles=(vehicle(6, -5.0, 0.8, -1.5),))
    assert len(crossings.vehicle_speeds(crawling, ROAD)) == 0


def test_on_simulated_tracks_the_accepted_gap_is_the_simulators_own_estimate():
    tracks = simulated_tracks.simulate(episodes=20, seed=3, fps=10.0, time_limit=30.0)
    compared = 0
    for clip, metrics in zip(tracks.dataset.clips, tracks.metrics, strict=True):
        accepted = [d for d in crossings.gap_decisions(clip, tracks.road, 10.0) if d.accepted]
        if not accepted:
            continue
        steps = run_episode(
            seed=metrics["seed"],
            options={"vehicle_speed": metrics["vehicle_speed"]},
            record=True,
            time_limit=30.0,
        ).trajectory
        # frame k is at t = (k - 1) dt; the row of t + dt holds the gap perceived at t,
        # the row of t the state at t: for a pedestrian that did not stop, the first
        # within DECISION_DISTANCE of the kerb (y = 0), where it decides
        k = round(accepted[0].time * 10.0)
        assert accepted[0].gap == pytest.approx(steps[k - 1]["gap"], rel=1e-9)
        if crossings.crossings(clip, tracks.road, 10.0)[0].waiting == 0:
            limit = -crossings.DECISION_DISTANCE
            assert steps[k - 2]["ped"][1] >= limit > steps[k - 3]["ped"][1]
            compared += 1
    assert compared >= 8


def test_on_simulated_tracks_the_decisions_agree_with_the_pedestrians_threshold():
    # a gap rejected above, or accepted below, the pedestrian's own tau_gap contradicts
    # it; measured as the pedestrian enters the kerb zone, 15 of 189 decisions did
    tracks = simulated_tracks.simulate(episodes=200, seed=1, fps=10.0, gap_mean=3.5, gap_std=1.0)
    decisions = contradicting = 0
    for clip, metrics in zip(tracks.dataset.clips, tracks.metrics, strict=True):
        for d in crossings.gap_decisions(clip, tracks.road, 10.0):
            decisions += 1
            contradicting += d.accepted != (d.gap > metrics["gap_threshold"])
    assert decisions >= 150
    assert contradicting <= 0.01 * decisions
