"""nashlab configs: typed frozen run configurations, step schedules, YAML presets with strict loading.

    from configs import load_config, scale_to_steps
    config = load_config("intersection/hl-fast", ["network.activation=gelu"])
    short = scale_to_steps(config, 2000)   # every schedule rescaled to end at step 2000

Nothing here imports torch: specs and configs validate without the trainer.
"""

from configs.budget import Budget, scale_to_steps
from configs.experiment import ExperimentConfig
from configs.loader import flatten, list_presets, load_config

__all__ = ["Budget", "ExperimentConfig", "flatten", "list_presets", "load_config", "scale_to_steps"]
