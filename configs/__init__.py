"""nashlab configs: typed frozen run configurations, step schedules, YAML presets with strict loading.

    from configs import load_config
    config = load_config("intersection/hl-fast", ["network.activation=gelu"])
"""

from configs.experiment import ExperimentConfig
from configs.loader import flatten, list_presets, load_config

__all__ = ["ExperimentConfig", "flatten", "list_presets", "load_config"]
