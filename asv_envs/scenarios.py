"""Compatibility import path of the first release; the code lives in `asv_envs.task (scenario, presets, random_scenario, guidance)`."""

from .task.guidance import PATH_LEN, SCALE_KINDS, SCALE_LEN, formation_scale, path_eval  # noqa: F401
from .task.presets import PRESET_NAMES, make_scenario, peng2020  # noqa: F401
from .task.random_scenario import FAMILIES, random_scenario  # noqa: F401
from .task.scenario import Disturbance, Formation, Mismatch, Path, Radii, Scenario, Sensor  # noqa: F401
