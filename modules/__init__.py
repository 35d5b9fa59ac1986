"""nashlab: modules."""
