"""nashlab: configs."""
