"""The largest lengths and rates any forecast or video may ask for: checked by the library
functions and by the command line's argument types alike, so both refuse the same inputs."""

from __future__ import annotations

MAX_SECONDS = 3600.0
"""The longest forecast or video a command makes (an hour; the paper's long horizon is 50 s)."""

MAX_FPS = 1000.0
"""The highest frame rate of a video."""
