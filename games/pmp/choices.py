"""Names of the solver's guess strategies, in a module without scipy so that ``nashlab generate --help``
can list them without loading the solver (:mod:`games.pmp.solve` documents and uses them)."""

STRATEGIES = ("neighbour", "consistent", "reference", "planned", "homotopy")
