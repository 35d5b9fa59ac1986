"""Names of the closed-loop options, in a module without torch so that ``nashlab evaluate --help`` and
argument parsing can list them without loading the rollout code (:mod:`evaluation.closed_loop` uses them)."""

from games.integrate import INTEGRATORS  # noqa: F401  (numpy only: still light)

VALUE_RULES = ("reference", "left")
