"""Method name -> LightningModule class; a new method is one file plus one line here."""

from __future__ import annotations

from modules.base import ValueLearner
from modules.hybrid import Hybrid
from modules.pontryagin import PontryaginRollouts
from modules.self_supervised import SelfSupervised
from modules.supervised import Supervised
from modules.value_hardening import ValueHardening

LEARNERS: dict[str, type[ValueLearner]] = {
    "supervised": Supervised,
    "self_supervised": SelfSupervised,
    "hybrid": Hybrid,
    "value_hardening": ValueHardening,
    "pontryagin": PontryaginRollouts,
}


def build_learner(config, game=None) -> ValueLearner:
    """The learner of an :class:`~configs.experiment.ExperimentConfig` (``game``: its game, already built)."""
    return LEARNERS[config.method.name](config, game)


def learner_class(config_dict: dict) -> type[ValueLearner]:
    """The learner class recorded in a checkpoint's hyper-parameters."""
    return LEARNERS[config_dict["method"]["name"]]
