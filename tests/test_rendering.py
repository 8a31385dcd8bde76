"""The frames of render() and the videos: shape, and everything drawn where the state says."""

import numpy as np
import pytest

from vpi_marl import crossing_v0, run_episode
from vpi_marl.params import make_params
from vpi_marl.rendering import (
    CAPTION_BACKGROUND,
    DESTINATION,
    FRAME_BLOCK,
    PEDESTRIAN,
    PIXELS_PER_METRE,
    PREDICTION,
    ROAD,
    SIDEWALK,
    VEHICLE,
    VEHICLE_OUTLINE,
    Renderer,
    caption_lines,
)
from vpi_marl.scenario import QUALITATIVE_SCENARIO
from vpi_marl.world import World


def colour(frame, renderer, x, y):
    row, col = renderer.pixel(x, y)
    return tuple(int(c) for c in frame[row, col])


def rgb_env(**kwargs):
    env = crossing_v0.parallel_env(render_mode="rgb_array", vehicle="oac", **kwargs)
    env.reset(seed=0, options=QUALITATIVE_SCENARIO)
    return env


def test_frames_have_one_shape_a_multiple_of_16_high():
    env = rgb_env()
    renderer = Renderer(env.params)
    frames = [env.render()]
    for _ in range(3):
        env.step({"pedestrian": np.array([0.0, 1.4], dtype=np.float32)})
        frames.append(env.render())
    for frame in frames:
        assert frame.dtype == np.uint8
        assert frame.shape == (renderer.height, renderer.width, 3)
    assert renderer.width == 720 and renderer.height % FRAME_BLOCK == 0
    assert renderer.scene_height == round(14.5 * PIXELS_PER_METRE)  # y in [-3.5, 11] m
    assert not np.array_equal(frames[0], frames[-1])


def test_pixel_map_is_metres_to_pixels():
    renderer = Renderer(make_params("paper"))
    assert renderer.pixel(-40.0, 11.0) == (0, 0)
    assert renderer.pixel(-40.0 + 1.01 / PIXELS_PER_METRE, 11.0 - 2.01 / PIXELS_PER_METRE) == (2, 1)
    assert renderer.pixel(0.0, 0.0) == (132, 480)
    # pixel() and the drawing agree: pixel centres lie inside their pixel.
    assert renderer.pixel(renderer.xs[37], renderer.ys[91]) == (91, 37)


@pytest.mark.parametrize(
    ("veh_s", "ped_x", "ped_y"),
    [(-20.0, 10.0, 5.0), (-5.0, -30.0, 1.0), (8.0, 3.0, -2.5)],
)
def test_vehicle_and_pedestrian_are_drawn_where_the_state_says(veh_s, ped_x, ped_y):
    env = rgb_env()
    p = env.params
    world = env.sim.world
    world.veh_s, world.ped_x, world.ped_y = veh_s, ped_x, ped_y
    frame = env.render()
    renderer = Renderer(p)
    x_min, x_max, y_min, y_max = world.vehicle_box()
    centre_x, centre_y = 0.5 * (x_min + x_max), 0.5 * (y_min + y_max)
    assert colour(frame, renderer, centre_x, centre_y) == VEHICLE
    assert colour(frame, renderer, x_min + 0.5, y_max - 0.3) == VEHICLE
    # the contour: its outline at the edge, the road just outside
    assert colour(frame, renderer, x_max - 0.5 / PIXELS_PER_METRE, centre_y) == VEHICLE_OUTLINE
    assert colour(frame, renderer, x_max + 2.0 / PIXELS_PER_METRE, centre_y) == ROAD
    assert colour(frame, renderer, x_min - 2.0 / PIXELS_PER_METRE, centre_y) == ROAD
    # the pedestrian's disc of radius R_p, and its surroundings
    assert colour(frame, renderer, ped_x, ped_y) == PEDESTRIAN
    inside = p.ped_radius - 1.0 / PIXELS_PER_METRE
    for dx, dy in ((inside, 0.0), (-inside, 0.0), (0.0, inside), (0.0, -inside)):
        assert colour(frame, renderer, ped_x + dx, ped_y + dy) == PEDESTRIAN
    outside = p.ped_radius + 2.0 / PIXELS_PER_METRE
    ground = ROAD if 0.0 < ped_y < p.road_width else SIDEWALK
    for dx, dy in ((outside, 0.0), (-outside, 0.0), (0.0, outside), (0.0, -outside)):
        assert colour(frame, renderer, ped_x + dx, ped_y + dy) == ground
    # far from both: the background
    assert colour(frame, renderer, 15.0, 0.5 * p.lane_width) == ROAD
    assert colour(frame, renderer, -38.0, -3.0) == SIDEWALK
    assert colour(frame, renderer, 0.0, p.destination_y) == DESTINATION


def test_predicted_positions_are_lighter_further_ahead():
    p = make_params("paper")
    renderer = Renderer(p)
    world = World(p, ped_x=15.0, ped_y=-3.0, veh_s=-35.0)
    prediction = np.array([[-20.0, 5.0, 0, 0], [-15.0, 5.0, 0, 0], [-10.0, 5.0, 0, 0]])
    scene = renderer.scene(world, prediction)
    assert scene.shape == (renderer.scene_height, renderer.width, 3)
    drawn = [np.array(colour(scene, renderer, x, 5.0), dtype=float) for x in (-20, -15, -10)]
    road, purple = np.array(ROAD, dtype=float), np.array(PREDICTION, dtype=float)
    to_purple = [np.linalg.norm(c - purple) for c in drawn]
    to_road = [np.linalg.norm(c - road) for c in drawn]
    assert to_purple[0] < to_purple[1] < to_purple[2]
    assert to_road[0] > to_road[1] > to_road[2] > 10.0
    assert colour(scene, renderer, -12.5, 5.0) == ROAD


def test_every_frame_of_an_episode_shows_the_state():
    p = make_params("paper")
    renderer = Renderer(p)
    checked = []

    def check(sim):
        frame = renderer.frame(sim)
        w = sim.world
        x_min, x_max, y_min, y_max = w.vehicle_box()
        if -40.0 < x_min and x_max < 20.0:  # in view
            assert colour(frame, renderer, 0.5 * (x_min + x_max), 0.5 * (y_min + y_max)) in (
                VEHICLE,
                PEDESTRIAN,  # the disc is drawn over the vehicle if they touch
            )
        assert colour(frame, renderer, w.ped_x, w.ped_y) == PEDESTRIAN
        checked.append(w.t)

    run_episode("paper", vehicle="mpc", options=QUALITATIVE_SCENARIO, on_step=check)
    assert len(checked) == p.n_steps + 1 and checked[0] == 0.0


def test_caption_shows_time_speeds_state_and_gap():
    env = rgb_env()
    for _ in range(12):
        env.step({"pedestrian": np.array([0.0, 0.5], dtype=np.float32)})
    first, second = caption_lines(env.sim)
    assert first.startswith("t =  1.2 s")
    assert f"v = {env.sim.world.veh_v:5.2f} m/s" in first and "u = " in first
    assert second.startswith(f"pedestrian: {env.sim.phase.label}")
    assert f"τ_gap = {QUALITATIVE_SCENARIO['gap_threshold']:.2f} s" in second
    assert f"t_gap = {env.sim.gap:6.2f} s" in second
    frame = env.render()
    strip = frame[Renderer(env.params).scene_height :]
    assert tuple(int(c) for c in strip[-1, -1]) == CAPTION_BACKGROUND
    dark = (strip.astype(int).sum(axis=2) < 200).sum()
    assert dark > 500  # the text is there, in dark pixels on the light strip
    env.step({"pedestrian": np.array([0.0, 0.5], dtype=np.float32)})
    assert not np.array_equal(env.render()[-40:], frame[-40:])  # the text follows the state


def test_render_before_reset_draws_no_prediction():
    env = crossing_v0.parallel_env(render_mode="rgb_array")
    frame = env.render()
    renderer = Renderer(env.params)
    assert frame.shape == (renderer.height, renderer.width, 3)
    assert not np.any(np.all(frame == PREDICTION, axis=2))


def test_a_vehicle_half_out_of_view_has_no_outline_at_the_view_edge():
    p = make_params("paper")
    renderer = Renderer(p)
    world = World(p, ped_x=0.0, ped_y=-2.0, veh_s=-40.0)
    scene = renderer.scene(world, None)
    row, _ = renderer.pixel(-40.0, p.lane_centre_y)
    assert tuple(int(c) for c in scene[row, 0]) == VEHICLE
    world.veh_s = -60.0  # wholly out of view: nothing drawn
    scene = renderer.scene(world, None)
    assert not np.any(np.all(scene == VEHICLE, axis=2) | np.all(scene == VEHICLE_OUTLINE, axis=2))
