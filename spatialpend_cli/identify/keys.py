"""The parameters identify fits as the config keys they are (regressor.PHYSICAL_NAMES <-> plant.*, plant.friction.*):
what --params names, what identified.yaml sets, and the range each key has (config/sections.py).
"""
from __future__ import annotations

from ..model import regressor

FRICTION_KEYS = {"theta2_viscous": "theta2_viscous_Nms", "theta2_coulomb": "theta2_coulomb_Nm",
                 "s5_viscous": "s5_viscous_Ns_m", "s5_coulomb": "s5_coulomb_N", "pendulum_viscous": "pendulum_viscous_Nms"}
GEOMETRY_KEYS = ("L1_mm", "L2_mm", "L3_mm", "L4_mm", "pendulum_length_mm", "gravity_m_s2")


def config_key(name: str) -> tuple[str, float]:
    """(config key, factor from SI to the key's unit) of a PHYSICAL_NAMES parameter."""
    from ..config import PLANT_FIT_KEYS

    if name in FRICTION_KEYS:
        return f"plant.friction.{FRICTION_KEYS[name]}", 1.0
    key, factor = PLANT_FIT_KEYS[name]
    return f"plant.{key}", factor


def parameter_names(text: str) -> tuple[str, ...]:
    """PHYSICAL_NAMES of the comma-separated config keys in text (with or without 'plant.'); ValueError names a bad one."""
    by_key = {config_key(n)[0]: n for n in regressor.PHYSICAL_NAMES}
    names = []
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        key = item if item.startswith("plant.") else f"plant.{item}"
        key = key if key in by_key else key.replace("plant.", "plant.friction.", 1)
        if key not in by_key:
            bare = item.removeprefix("plant.").removeprefix("mechanism.")
            if bare in GEOMETRY_KEYS:
                raise ValueError(f"--params {item}: a length (or gravity) is geometry, known from the drawing: not fitted")
            raise ValueError(f"--params {item}: not a fittable plant key; choose from "
                             + ", ".join(k.removeprefix("plant.") for k in by_key))
        names.append(by_key[key])
    if not names:
        raise ValueError("--params: name at least one plant key to fit")
    return tuple(dict.fromkeys(names))


def key_range(name: str) -> tuple[float, float, bool]:
    """(low, high, above) of a PHYSICAL_NAMES parameter's config key, in the key's unit (schema.Ranged)."""
    from ..schema import number_range
    from ..config.sections import FrictionConfig, PlantConfig

    section, _, field = config_key(name)[0].removeprefix("plant.").rpartition(".")
    info = (FrictionConfig if section == "friction" else PlantConfig).model_fields[field]
    return number_range(info.annotation, info.metadata)
