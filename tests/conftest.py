import os

# Entry-point plugins must not change what the core tests see.
os.environ.setdefault("VPI_MARL_DISABLE_PLUGIN_AUTOLOAD", "1")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
