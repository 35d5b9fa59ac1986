"""nashlab: evaluation."""
