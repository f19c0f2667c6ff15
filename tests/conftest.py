"""The test helpers (``joint_envs``, ``short_runs``) import by name from every folder of the suite."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
