"""Monospaced text on numpy frames: glyph coverage, cached tiles, drawing and clipping."""

import numpy as np

from vpi_marl.text import MonoText, mono_text

WHITE = (255, 255, 255)
BLACK = (0, 0, 0)
FILL = 7  # a frame value no tile of WHITE on BLACK produces where there is no ink


def test_mono_text_is_shared_per_size():
    assert mono_text(12) is mono_text(12)
    assert mono_text(12) is not mono_text(24)
    small, big = mono_text(12), mono_text(24)
    assert big.line_height > small.line_height and big.cell_width > small.cell_width


def test_coverage_is_a_cell_in_zero_one_and_empty_for_a_space():
    text = mono_text(12)
    coverage = text.coverage("M")
    assert coverage.shape == (text.line_height, text.cell_width)
    assert coverage.dtype == np.float32
    assert coverage.min() == 0.0 and coverage.max() == 1.0  # solid strokes and background
    assert not text.coverage(" ").any()


def test_tile_blends_colour_over_background_by_coverage():
    text = MonoText(12)  # its own cache
    colour, background = (200, 100, 0), (0, 50, 250)
    tile = text.tile("M", colour, background)
    assert tile.shape == (text.line_height, text.cell_width, 3) and tile.dtype == np.uint8
    alpha = text.coverage("M")[:, :, None]
    expected = np.asarray(background) + alpha * (np.asarray(colour) - np.asarray(background))
    assert np.abs(tile.astype(float) - expected).max() <= 0.5  # rounded, not truncated
    assert (tile[text.coverage("M") == 1.0] == colour).all()
    assert (tile[text.coverage("M") == 0.0] == background).all()
    # a space, or ink of the background's colour, is the background only
    assert (text.tile(" ", colour, background) == background).all()
    assert (text.tile("M", background, background) == background).all()


def test_tiles_are_cached_per_character_and_colours():
    text = MonoText(12)
    tile = text.tile("a", WHITE, BLACK)
    assert text.tile("a", WHITE, BLACK) is tile
    assert text.tile("a", BLACK, WHITE) is not tile
    assert not np.array_equal(text.tile("b", WHITE, BLACK), tile)


def test_draw_puts_the_lines_cells_at_row_and_col_and_nothing_else():
    text = mono_text(12)
    frame = np.full((40, 60, 3), FILL, np.uint8)
    text.draw(frame, "ab", 5, 3, WHITE, BLACK)
    height, width = text.line_height, 2 * text.cell_width
    cells = np.hstack([text.tile("a", WHITE, BLACK), text.tile("b", WHITE, BLACK)])
    assert np.array_equal(frame[5 : 5 + height, 3 : 3 + width], cells)
    outside = np.ones(frame.shape[:2], bool)
    outside[5 : 5 + height, 3 : 3 + width] = False
    assert (frame[outside] == FILL).all()


def test_draw_cuts_the_text_at_the_right_and_bottom_edges():
    text = mono_text(12)
    frame = np.full((20, 30, 3), FILL, np.uint8)
    row, col = 20 - 4, 30 - 10  # room for 4 rows and 10 columns of a long line
    text.draw(frame, "MMMMMMMM", row, col, WHITE, BLACK)
    cells = np.hstack([text.tile("M", WHITE, BLACK)] * 8)
    assert np.array_equal(frame[row:, col:], cells[:4, :10])
    assert (frame[:row] == FILL).all() and (frame[:, :col] == FILL).all()


def test_draw_outside_the_frame_or_an_empty_line_changes_nothing():
    text = mono_text(12)
    frame = np.full((20, 30, 3), FILL, np.uint8)
    text.draw(frame, "", 0, 0, WHITE, BLACK)
    text.draw(frame, "abc", 20, 0, WHITE, BLACK)  # below the bottom edge
    text.draw(frame, "abc", 0, 30, WHITE, BLACK)  # past the right edge
    assert (frame == FILL).all()
