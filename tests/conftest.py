import os

import pytest

# Entry-point plugins must not change what the core tests see.
os.environ.setdefault("VPI_MARL_DISABLE_PLUGIN_AUTOLOAD", "1")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


@pytest.fixture
def real_time_off(monkeypatch):
    """``human`` rendering at real time sleeps 1 / fps per frame: not in the tests."""
    pygame = pytest.importorskip("pygame", reason="render_mode='human' needs the human extra")

    class Clock:
        def tick(self, fps=0):
            return 0

    monkeypatch.setattr(pygame.time, "Clock", Clock)
