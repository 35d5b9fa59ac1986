"""nashlab: service."""
