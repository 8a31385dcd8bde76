"""Top-down frames of the crossing: the one drawing code of ``render()``, videos and figures.

A frame is the scene (road and lanes, the vehicle's contour, the pedestrian's disc of
radius R_p, the waiting area, the destination, a scenario's parked cars and the
vehicle's predicted pedestrian positions, lighter further ahead) above a caption strip
(time, speeds, the vehicle's command, the pedestrian's state, its gap estimate and
accepted gap). Everything is drawn with numpy; the caption's glyphs are rasterised once
(:mod:`vpi_marl.text`).
``human`` mode shows frames in a pygame window (the ``human`` extra).

The view is fixed on the crossing (unless given): x in :data:`VIEW_X`, y from
``ped_start_y - 1.5`` to ``destination_y + 1`` [m], :data:`PIXELS_PER_METRE` pixels per
metre; :meth:`Renderer.pixel` is the metre-to-pixel map. The frame height is rounded up
to a multiple of 16 pixels (the caption strip takes the rest), so video encoders take
frames unscaled.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from vpi_marl.params import Params
from vpi_marl.simulation import Simulation
from vpi_marl.text import mono_text
from vpi_marl.world import CROSSING_X, World

PIXELS_PER_METRE = 12.0
VIEW_X = (-40.0, 20.0)  # [m]
#: Frame heights are multiples of this [px] (video codecs work on 16 x 16 blocks).
FRAME_BLOCK = 16
CAPTION_FONT_SIZE = 13  # [px]
CAPTION_MARGIN = 5  # [px], around the caption's lines
CAPTION_LINES = 2

Colour = tuple[int, int, int]
SIDEWALK: Colour = (205, 205, 200)
ROAD: Colour = (70, 70, 75)
MARKING: Colour = (240, 240, 240)
VEHICLE: Colour = (240, 200, 30)
VEHICLE_OUTLINE: Colour = (25, 25, 25)
OCCLUDER: Colour = (120, 130, 150)  #: a scenario's parked cars
PEDESTRIAN: Colour = (220, 40, 40)
PREDICTION: Colour = (150, 60, 190)
DESTINATION: Colour = (40, 80, 220)
CAPTION_BACKGROUND: Colour = (250, 250, 250)
CAPTION_TEXT: Colour = (20, 20, 20)

#: Opacity of the nearest and the furthest predicted position.
PREDICTION_ALPHA = (0.8, 0.12)


def _number(value: float, width: int, digits: int = 2) -> str:
    if math.isinf(value):
        return ("inf" if value > 0 else "-inf").rjust(width)
    return f"{value:{width}.{digits}f}"


def caption_lines(sim: Simulation) -> tuple[str, str]:
    """The two caption lines of ``sim``'s current state."""
    w = sim.world
    gap = min(max(sim.gap, -999.0), 999.0) if math.isfinite(sim.gap) else sim.gap
    speed = math.hypot(w.ped_vx, w.ped_vy)
    return (
        f"t = {w.t:4.1f} s   vehicle: v = {w.veh_v:5.2f} m/s,  u = {w.veh_u:+5.2f} m/s²",
        f"pedestrian: {sim.phase.label:<8} {speed:4.2f} m/s   "
        f"gap t_gap = {_number(gap, 6)} s,  τ_gap = {w.gap_threshold:.2f} s",
    )


class Renderer:
    """Draws frames for one parameter set; the static background is drawn once."""

    def __init__(
        self,
        params: Params,
        view_y: tuple[float, float] | None = None,
        marks: bool = True,
        view_x: tuple[float, float] = VIEW_X,
    ) -> None:
        """Frames of ``params``' road.

        ``view_y`` [m] overrides the rows in view, ``view_x`` the columns;
        ``marks=False`` leaves out the paper's waiting area and destination.
        """
        self.params = params
        self.marks = marks
        self.view_x = view_x
        self.y_low = params.ped_start_y - 1.5 if view_y is None else view_y[0]
        self.y_high = params.destination_y + 1.0 if view_y is None else view_y[1]
        self.width = round((view_x[1] - view_x[0]) * PIXELS_PER_METRE)
        #: Rows of the scene; the caption strip lies below them.
        self.scene_height = round((self.y_high - self.y_low) * PIXELS_PER_METRE)
        self.text = mono_text(CAPTION_FONT_SIZE)
        needed = self.scene_height + CAPTION_LINES * self.text.line_height + 2 * CAPTION_MARGIN
        self.height = -(-needed // FRAME_BLOCK) * FRAME_BLOCK
        self.xs = view_x[0] + (np.arange(self.width) + 0.5) / PIXELS_PER_METRE
        self.ys = self.y_high - (np.arange(self.scene_height) + 0.5) / PIXELS_PER_METRE
        self.background = self._draw_background()
        self._blank_caption = np.empty((self.height - self.scene_height, self.width, 3), np.uint8)
        self._blank_caption[:] = CAPTION_BACKGROUND
        self._window: Any = None
        self._clock: Any = None

    def pixel(self, x: float, y: float) -> tuple[int, int]:
        """The ``(row, column)`` of the scene pixel that contains the point ``(x, y)`` [m]."""
        return (
            math.floor((self.y_high - y) * PIXELS_PER_METRE),
            math.floor((x - self.view_x[0]) * PIXELS_PER_METRE),
        )

    def _rows(self, y_min: float, y_max: float) -> slice:
        top = int(np.searchsorted(-self.ys, -y_max))
        bottom = int(np.searchsorted(-self.ys, -y_min))
        return slice(top, bottom)

    def _cols(self, x_min: float, x_max: float) -> slice:
        return slice(int(np.searchsorted(self.xs, x_min)), int(np.searchsorted(self.xs, x_max)))

    def _draw_background(self) -> np.ndarray:
        p = self.params
        frame = np.empty((self.scene_height, self.width, 3), dtype=np.uint8)
        frame[:] = SIDEWALK
        frame[self._rows(0.0, p.road_width)] = ROAD
        line = 0.06
        for edge in (0.0, p.road_width):
            frame[self._rows(edge - line, edge + line)] = MARKING
        dashes = (np.floor(self.xs / 1.5) % 2 == 0)[None, :]
        for lane in range(1, p.num_lanes):
            rows = self._rows(lane * p.lane_width - line, lane * p.lane_width + line)
            band = frame[rows]
            band[np.broadcast_to(dashes, band.shape[:2])] = MARKING
        if self.marks:
            self._disc(frame, CROSSING_X, p.wait_y, p.wait_tolerance, PEDESTRIAN, ring=0.08)
            self._cross_mark(frame, CROSSING_X, p.destination_y, 0.35, DESTINATION)
        return frame

    def _disc(
        self,
        frame: np.ndarray,
        x: float,
        y: float,
        radius: float,
        colour: Colour,
        ring: float | None = None,
    ) -> None:
        radius = max(radius, 1.5 / PIXELS_PER_METRE)
        rows, cols = self._rows(y - radius, y + radius), self._cols(x - radius, x + radius)
        dx = self.xs[cols][None, :] - x
        dy = self.ys[rows][:, None] - y
        dist2 = dx * dx + dy * dy
        mask = dist2 <= radius * radius
        if ring is not None:
            mask &= dist2 >= (radius - ring) ** 2
        frame[rows, cols][mask] = colour

    def _cross_mark(
        self, frame: np.ndarray, x: float, y: float, half: float, colour: Colour
    ) -> None:
        rows, cols = self._rows(y - half, y + half), self._cols(x - half, x + half)
        dx = self.xs[cols][None, :] - x
        dy = self.ys[rows][:, None] - y
        width = 1.2 / PIXELS_PER_METRE
        mask = (np.abs(dx - dy) < width) | (np.abs(dx + dy) < width)
        frame[rows, cols][mask] = colour

    def _predictions(self, frame: np.ndarray, points: np.ndarray, radius: float) -> None:
        """Discs at ``points`` (nearest first), opacity falling from near to far.

        Discs of one colour blend in any order to ``C + (B - C) prod(1 - alpha)`` over
        the discs covering a pixel, so all are drawn at once.
        """
        near, far = PREDICTION_ALPHA
        alphas = np.linspace(near, far, len(points)) if len(points) > 1 else np.array([near])
        radius = max(radius, 1.5 / PIXELS_PER_METRE)
        xs, ys = points[:, 0], points[:, 1]
        seen = (
            (xs > self.view_x[0] - radius)
            & (xs < self.view_x[1] + radius)
            & (ys > self.y_low - radius)
            & (ys < self.y_high + radius)
        )
        if not seen.any():
            return
        xs, ys, alphas = xs[seen], ys[seen], alphas[seen]
        rows = self._rows(float(ys.min()) - radius, float(ys.max()) + radius)
        cols = self._cols(float(xs.min()) - radius, float(xs.max()) + radius)
        dx = self.xs[cols][None, None, :] - xs[:, None, None]
        dy = self.ys[rows][None, :, None] - ys[:, None, None]
        covered = dx * dx + dy * dy <= radius * radius
        transmitted = np.exp(np.tensordot(np.log1p(-alphas), covered, axes=1))
        mask = transmitted < 1.0
        patch = frame[rows, cols]
        colour = np.asarray(PREDICTION, dtype=float)
        blended = colour + (patch[mask] - colour) * transmitted[mask][:, None]
        patch[mask] = (blended + 0.5).astype(np.uint8)

    def _box(
        self, frame: np.ndarray, bounds: tuple[float, float, float, float], colour: Colour
    ) -> None:
        """A rectangle ``(x_min, x_max, y_min, y_max)``: filled, outlined where in view."""
        x_min, x_max, y_min, y_max = bounds
        box = frame[self._rows(y_min, y_max), self._cols(x_min, x_max)]
        if box.size == 0:
            return
        box[:] = colour
        box[0], box[-1] = VEHICLE_OUTLINE, VEHICLE_OUTLINE
        if x_min >= self.view_x[0]:
            box[:, 0] = VEHICLE_OUTLINE
        if x_max <= self.view_x[1]:
            box[:, -1] = VEHICLE_OUTLINE

    def scene(
        self,
        world: World,
        prediction: np.ndarray | None,
        occluders: tuple[tuple[float, float, float, float], ...] = (),
    ) -> np.ndarray:
        """The ``(scene_height, W, 3)`` uint8 scene of ``world``, without the caption.

        ``prediction`` holds the predicted pedestrian states (x, y first), nearest first;
        they are drawn furthest first, each more opaque than the one after it.
        ``occluders`` (a scenario's parked cars) are drawn under the road users.
        """
        p = self.params
        frame = self.background.copy()
        for bounds in occluders:
            self._box(frame, bounds, OCCLUDER)
        if prediction is not None and len(prediction):
            self._predictions(frame, prediction[:, :2], p.ped_radius)
        self._box(frame, world.vehicle_box(), VEHICLE)
        self._disc(frame, world.ped_x, world.ped_y, p.ped_radius, PEDESTRIAN)
        return frame

    def crowd_scene(
        self,
        vehicles: list[tuple[float, float, float, float]],
        pedestrians: list[tuple[float, float]],
        occluders: tuple[tuple[float, float, float, float], ...] = (),
    ) -> np.ndarray:
        """The scene of a crowd: occluders, then every vehicle rectangle and pedestrian disc."""
        frame = self.background.copy()
        for bounds in occluders:
            self._box(frame, bounds, OCCLUDER)
        for bounds in vehicles:
            self._box(frame, bounds, VEHICLE)
        for x, y in pedestrians:
            self._disc(frame, x, y, self.params.ped_radius, PEDESTRIAN)
        return frame

    def caption(self, lines: tuple[str, ...]) -> np.ndarray:
        """The ``(height - scene_height, W, 3)`` uint8 caption strip showing ``lines``."""
        strip = self._blank_caption.copy()
        for n, line in enumerate(lines):
            row = CAPTION_MARGIN + n * self.text.line_height
            self.text.draw(strip, line, row, 2 * CAPTION_MARGIN, CAPTION_TEXT, CAPTION_BACKGROUND)
        return strip

    def frame(self, sim: Simulation) -> np.ndarray:
        """An ``(H, W, 3)`` uint8 frame of ``sim`` now: the scene and its caption.

        The predicted positions are the vehicle's predictor's output from the observed
        track (the prediction its controller uses in the next step), once the
        simulation has been reset.
        """
        prediction = sim.track.predicted() if sim.track.length else None
        occluders = sim.scenario.occluders if sim.scenario is not None else ()
        out = np.empty((self.height, self.width, 3), dtype=np.uint8)
        out[: self.scene_height] = self.scene(sim.world, prediction, occluders)
        out[self.scene_height :] = self.caption(caption_lines(sim))
        return out

    def show(self, frame: np.ndarray, fps: float, title: str) -> None:
        """Show ``frame`` in a pygame window titled ``title`` (created on first use)."""
        try:
            import pygame
        except ImportError as error:
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled(
                "render_mode='human' needs pygame: pip install 'vpi-marl[human]'"
            ) from error
        if self._window is None:
            pygame.init()
            pygame.display.init()
            self._window = pygame.display.set_mode((self.width, self.height))
            self._clock = pygame.time.Clock()
        pygame.display.set_caption(title)
        pygame.event.pump()
        surface = pygame.surfarray.make_surface(frame.swapaxes(0, 1))
        self._window.blit(surface, (0, 0))
        pygame.display.flip()
        self._clock.tick(fps)

    def close(self) -> None:
        """Close the window, if one is open."""
        if self._window is not None:
            import pygame

            pygame.display.quit()
            pygame.quit()
            self._window = None
