"""Animations of episodes: frames to a GIF (Pillow, no extra) or an MP4 (the ``video`` extra).

:class:`VideoWriter` takes frames as they are drawn (:meth:`vpi_marl.rendering.Renderer.frame`
or ``env.render()`` in ``rgb_array`` mode), so an episode is never held in memory as RGB
frames: a GIF keeps one palette image per frame until it is written, an MP4 is encoded
as it goes by imageio with the ffmpeg binary that imageio-ffmpeg ships in its wheel.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from PIL import Image

#: The file types :class:`VideoWriter` writes, by suffix.
VIDEO_SUFFIXES: tuple[str, ...] = (".gif", ".mp4")


def _check_fps(fps: float) -> float:
    if isinstance(fps, bool) or not isinstance(fps, int | float) or not math.isfinite(fps):
        raise ValueError(f"fps = {fps!r}: expected a finite number of frames per second > 0")
    if fps <= 0.0:
        raise ValueError(f"fps = {fps!r}: expected a finite number of frames per second > 0")
    return float(fps)


def _imageio(path: Path) -> Any:
    try:
        import imageio.v2 as imageio
        import imageio_ffmpeg  # noqa: F401 (the ffmpeg binary imageio uses)
    except ImportError as error:
        raise ImportError(
            f"writing {str(path)!r} needs imageio and imageio-ffmpeg: "
            "pip install 'vpi-marl[video]' (a .gif needs no extra)"
        ) from error
    return imageio


class VideoWriter:
    """Writes frames to ``path`` (``.gif`` or ``.mp4``) at ``fps`` frames per second.

    Use it as a context manager, or call :meth:`close`; the file is written (an MP4 is
    opened) only once frames have come, and a context left by an exception leaves no
    file behind. GIF frame durations are whole milliseconds, and
    most viewers round them to 10 ms.

    Raises:
        ValueError: for a suffix other than :data:`VIDEO_SUFFIXES` or an invalid ``fps``.
        ImportError: for an ``.mp4`` without the ``video`` extra (imageio, imageio-ffmpeg).
    """

    def __init__(self, path: str | Path, fps: float) -> None:
        self.path = Path(path)
        self.fps = _check_fps(fps)
        self.suffix = self.path.suffix.lower()
        if self.suffix not in VIDEO_SUFFIXES:
            raise ValueError(
                f"video path {str(self.path)!r} has suffix {self.path.suffix!r}; "
                f"expected one of {list(VIDEO_SUFFIXES)}"
            )
        self._imageio = _imageio(self.path) if self.suffix == ".mp4" else None
        self._mp4: Any = None
        self._gif: list[Image.Image] = []
        self._shape: tuple[int, ...] | None = None
        #: Frames appended so far.
        self.frames = 0

    def append(self, frame: np.ndarray) -> None:
        """Add one ``(H, W, 3)`` uint8 frame; every frame must have the first one's shape."""
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(
                f"frame of dtype {frame.dtype} and shape {frame.shape}: expected an "
                "(H, W, 3) uint8 array"
            )
        if self._shape is None:
            self._shape = frame.shape
        elif frame.shape != self._shape:
            raise ValueError(f"frame of shape {frame.shape}; the first frame had {self._shape}")
        if self._imageio is not None:
            if self._mp4 is None:
                self._mp4 = self._imageio.get_writer(
                    self.path,
                    format="FFMPEG",
                    fps=self.fps,
                    codec="libx264",
                    pixelformat="yuv420p",
                    macro_block_size=16,
                    ffmpeg_log_level="error",
                )
            self._mp4.append_data(frame)
        else:
            image = Image.fromarray(frame)
            self._gif.append(
                image.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
            )
        self.frames += 1

    def close(self) -> Path:
        """Finish the file and return its path.

        Raises:
            ValueError: if no frame was appended (nothing is written).
        """
        if self._mp4 is not None:
            self._mp4.close()
            self._mp4 = None
        elif self._gif:
            first, *rest = self._gif
            first.save(
                self.path,
                save_all=True,
                append_images=rest,
                duration=round(1000.0 / self.fps),
                loop=0,
            )
            self._gif = []
        elif self.frames == 0:
            raise ValueError(f"no frames to write to {str(self.path)!r}")
        return self.path

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if kind is None:
            self.close()
            return
        # On an error nothing is kept: a GIF was not written yet, a partial MP4 goes.
        self._gif = []
        if self._mp4 is not None:
            self._mp4.close()
            self._mp4 = None
            self.path.unlink(missing_ok=True)


def write_video(frames: Iterable[np.ndarray], path: str | Path, fps: float) -> Path:
    """Write ``frames`` (``(H, W, 3)`` uint8 arrays) to ``path`` (``.gif`` or ``.mp4``).

    Raises:
        ValueError: for an unknown suffix, an invalid ``fps``, no frames or mixed shapes.
        ImportError: for an ``.mp4`` without the ``video`` extra.
    """
    with VideoWriter(path, fps) as writer:
        for frame in frames:
            writer.append(frame)
    return writer.path
