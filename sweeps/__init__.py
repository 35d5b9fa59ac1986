"""nashlab: sweeps."""
