"""Shared test configuration."""

import os

# SDL must never try to open a window or audio device in tests.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MAVLINK20", "1")
