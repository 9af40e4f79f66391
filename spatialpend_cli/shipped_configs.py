"""Where the configs shipped with the package are (paths only).

Kept apart from config.py, which re-exports them, so that what only names a shipped config (the
defaults of the command line's options) loads neither pydantic nor the config models.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

# The configs shipped inside the package (package data, so a wheel has them too). A wheel installs
# as files on disk; a zipped package has no file-system path and fails loudly here (no __fspath__).
SHIPPED_CONFIGS_DIR = Path(os.fspath(resources.files(__package__) / "configs"))
DEFAULT_CONFIG = SHIPPED_CONFIGS_DIR / "default.yaml"
DEFAULT_SWEEPS_DIR = SHIPPED_CONFIGS_DIR / "sweeps"
DEFAULT_ROA_SPEC = SHIPPED_CONFIGS_DIR / "roa.yaml"   # `spatialpend roa` and the report's region-of-attraction stage
DEFAULT_CALIBRATED_CONFIG = SHIPPED_CONFIGS_DIR / "paper_calibrated.yaml"
RIG_CONFIG = SHIPPED_CONFIGS_DIR / "rig.yaml"   # a plausible bench rig (extends the default)
# Where `spatialpend calibrate` writes by default: relative, so under the current folder (in a
# checkout's root that is the shipped file, through the top-level configs link; never site-packages).
CALIBRATE_TARGET = Path("configs") / "paper_calibrated.yaml"
