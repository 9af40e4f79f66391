"""Validated configuration: the config's sections, YAML loading, ``--set`` overrides, the shipped configs.

The contract: a config file is a YAML mapping of sections (``mechanism``, ``plant``, ...), each a
pydantic model whose keys carry their unit in their name (sections.py, on the base of base.py);
``configs/default.yaml`` (shipped inside the package: :data:`DEFAULT_CONFIG`) is the one place the
defaults live, and a smaller file can start from it with ``extends:`` (loading.py). Every file is
read through safe_yaml.py. Bad input of any kind is a :class:`ConfigError` whose message is one
line naming the file and the key. ``Config``'s converters hand the numerical core plain SI objects.

This module itself loads nothing heavy: the shipped configs' paths and ConfigError are here, so
that what only names them (the command line's option defaults, cost.py) loads no pydantic; every
other name (``Config``, ``load_config``, the section models, ...) is loading.py's, imported the
first time it is asked for.
"""

from __future__ import annotations

import importlib
import os
from importlib import resources
from pathlib import Path


class ConfigError(ValueError):
    """Bad user input in a config file or override; the message is one line naming file and key."""


# The configs shipped inside the package (package data, so a wheel has them too). A wheel installs
# as files on disk; a zipped package has no file-system path and fails loudly here (no __fspath__).
SHIPPED_CONFIGS_DIR = Path(os.fspath(resources.files("spatialpend_cli") / "configs"))
DEFAULT_CONFIG = SHIPPED_CONFIGS_DIR / "default.yaml"
DEFAULT_SWEEPS_DIR = SHIPPED_CONFIGS_DIR / "sweeps"
DEFAULT_ROA_SPEC = SHIPPED_CONFIGS_DIR / "roa.yaml"   # `spatialpend roa` and the report's region-of-attraction stage
DEFAULT_CALIBRATED_CONFIG = SHIPPED_CONFIGS_DIR / "paper_calibrated.yaml"
RIG_CONFIG = SHIPPED_CONFIGS_DIR / "rig.yaml"   # a plausible bench rig (extends the default)
# Where `spatialpend calibrate` writes by default: relative, so under the current folder (in a
# checkout's root that is the shipped file, through the top-level configs link; never site-packages).
CALIBRATE_TARGET = Path("configs") / "paper_calibrated.yaml"


def __getattr__(name: str):
    """Every other name is loading.py's (the Config model, load_config, the sections), loaded on first use."""
    if name.startswith("__") or name == "loading":
        raise AttributeError(name)
    loading = importlib.import_module(f"{__name__}.loading")
    try:
        return getattr(loading, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
