"""Top-down frames of the crossing: road, vehicle, pedestrian and its predicted positions.

Frames are drawn with numpy alone (``rgb_array``); ``human`` mode shows them in a pygame
window (the ``human`` extra). The view is fixed on the crossing: x in [-40, 20] m.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vpi_marl.params import Params
from vpi_marl.world import CROSSING_X, World

PIXELS_PER_METRE = 12.0
VIEW_X = (-40.0, 20.0)  # [m]

SIDEWALK = (205, 205, 200)
ROAD = (70, 70, 75)
MARKING = (240, 240, 240)
VEHICLE = (240, 200, 30)
PEDESTRIAN = (220, 40, 40)
PREDICTION = (150, 60, 190)
DESTINATION = (40, 80, 220)


class Renderer:
    """Draws frames for one parameter set; the static background is drawn once."""

    def __init__(self, params: Params) -> None:
        self.params = params
        self.y_low = params.ped_start_y - 1.5
        self.y_high = params.destination_y + 1.0
        self.width = round((VIEW_X[1] - VIEW_X[0]) * PIXELS_PER_METRE)
        self.height = round((self.y_high - self.y_low) * PIXELS_PER_METRE)
        self.xs = VIEW_X[0] + (np.arange(self.width) + 0.5) / PIXELS_PER_METRE
        self.ys = self.y_high - (np.arange(self.height) + 0.5) / PIXELS_PER_METRE
        self.background = self._draw_background()
        self._window: Any = None
        self._clock: Any = None

    def _rows(self, y_min: float, y_max: float) -> slice:
        top = int(np.searchsorted(-self.ys, -y_max))
        bottom = int(np.searchsorted(-self.ys, -y_min))
        return slice(top, bottom)

    def _cols(self, x_min: float, x_max: float) -> slice:
        return slice(int(np.searchsorted(self.xs, x_min)), int(np.searchsorted(self.xs, x_max)))

    def _draw_background(self) -> np.ndarray:
        p = self.params
        frame = np.empty((self.height, self.width, 3), dtype=np.uint8)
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
        self._disc(frame, CROSSING_X, p.wait_y, p.wait_tolerance, PEDESTRIAN, ring=0.08)
        self._cross_mark(frame, CROSSING_X, p.destination_y, 0.35, DESTINATION)
        return frame

    def _disc(
        self,
        frame: np.ndarray,
        x: float,
        y: float,
        radius: float,
        colour: tuple[int, int, int],
        alpha: float = 1.0,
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
        patch = frame[rows, cols]
        blended = (1.0 - alpha) * patch[mask] + alpha * np.asarray(colour, dtype=float)
        patch[mask] = blended.astype(np.uint8)

    def _cross_mark(
        self, frame: np.ndarray, x: float, y: float, half: float, colour: tuple[int, int, int]
    ) -> None:
        rows, cols = self._rows(y - half, y + half), self._cols(x - half, x + half)
        dx = self.xs[cols][None, :] - x
        dy = self.ys[rows][:, None] - y
        width = 1.2 / PIXELS_PER_METRE
        mask = (np.abs(dx - dy) < width) | (np.abs(dx + dy) < width)
        frame[rows, cols][mask] = colour

    def frame(self, world: World, prediction: np.ndarray | None) -> np.ndarray:
        """An ``(H, W, 3)`` uint8 frame of ``world`` with the predicted positions."""
        p = self.params
        frame = self.background.copy()
        if prediction is not None:
            count = len(prediction)
            for n, (x, y) in enumerate(prediction[:, :2]):
                alpha = 0.6 * (1.0 - n / max(count, 1)) + 0.1
                self._disc(frame, float(x), float(y), p.ped_radius, PREDICTION, alpha=alpha)
        x_min, x_max, y_min, y_max = world.vehicle_box()
        frame[self._rows(y_min, y_max), self._cols(x_min, x_max)] = VEHICLE
        self._disc(frame, world.ped_x, world.ped_y, p.ped_radius, PEDESTRIAN)
        return frame

    def show(self, frame: np.ndarray, fps: int, caption: str) -> None:
        """Show ``frame`` in a pygame window (created on first use)."""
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
        pygame.display.set_caption(caption)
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
