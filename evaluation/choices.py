"""Names of the closed-loop options, in a module without torch so that ``nashlab evaluate --help`` and
argument parsing can list them without loading the rollout code (:mod:`evaluation.closed_loop` uses them)."""

INTEGRATORS = ("semi_implicit", "euler", "rk4", "trapezoid")
VALUE_RULES = ("reference", "left")
