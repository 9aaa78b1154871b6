"""catwarp: Constraints-as-Terminations PPO for humanoids, native on MuJoCo-Warp."""

import os
import time

# The first catwarp code a process runs: start-up figures count the imports from here.
STARTED = time.perf_counter()

import warp as wp  # noqa: E402

# Warp prints a line per module load; keep the console for the training progress line.
if os.environ.get("CATWARP_VERBOSE", "0") == "0":
  wp.config.quiet = True
  wp.config.log_level = wp.LOG_WARNING

__version__ = "0.1.0"
