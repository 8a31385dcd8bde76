"""Monospaced text on numpy frames: glyphs rasterised once by Pillow, composed with numpy.

Setting a caption with Pillow on every frame costs about 0.5 ms; copying cached glyph
cells costs a tenth of that, which matters to ``render()`` in RL loops. The font is
DejaVu Sans Mono, shipped with matplotlib, so no system font is needed.
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
from matplotlib import get_data_path
from PIL import Image, ImageDraw, ImageFont

Colour = tuple[int, int, int]


class MonoText:
    """Draws lines of text in DejaVu Sans Mono at ``size`` pixels onto RGB arrays."""

    def __init__(self, size: int) -> None:
        path = Path(get_data_path()) / "fonts" / "ttf" / "DejaVuSansMono.ttf"
        self.font = ImageFont.truetype(str(path), size)
        ascent, descent = self.font.getmetrics()
        #: Height of a line and width of a character cell [px].
        self.line_height = ascent + descent
        self.cell_width = math.ceil(self.font.getlength("M"))
        self._tiles: dict[tuple[str, Colour, Colour], np.ndarray] = {}

    def coverage(self, char: str) -> np.ndarray:
        """The ``(line_height, cell_width)`` coverage of ``char``, in [0, 1]."""
        image = Image.new("L", (self.cell_width, self.line_height), 0)
        ImageDraw.Draw(image).text((0, 0), char, fill=255, font=self.font)
        return np.asarray(image, dtype=np.float32) / 255.0

    def tile(self, char: str, colour: Colour, background: Colour) -> np.ndarray:
        """The ``(line_height, cell_width, 3)`` uint8 cell of ``char`` (cached)."""
        key = (char, colour, background)
        tile = self._tiles.get(key)
        if tile is None:
            base = np.asarray(background, dtype=np.float32)
            ink = np.asarray(colour, dtype=np.float32) - base
            alpha = self.coverage(char)[:, :, None]
            tile = self._tiles[key] = (base + alpha * ink + 0.5).astype(np.uint8)
        return tile

    def draw(
        self, frame: np.ndarray, line: str, row: int, col: int, colour: Colour, background: Colour
    ) -> None:
        """Draw ``line`` with its top left corner at ``(row, col)``, on ``background``.

        The text is cut at the frame's right and bottom edges.
        """
        if not line:
            return
        cells = np.hstack([self.tile(char, colour, background) for char in line])
        height = min(self.line_height, frame.shape[0] - row)
        width = min(cells.shape[1], frame.shape[1] - col)
        if height > 0 and width > 0:
            frame[row : row + height, col : col + width] = cells[:height, :width]


@cache
def mono_text(size: int) -> MonoText:
    """The shared :class:`MonoText` of ``size`` pixels."""
    return MonoText(size)
