"""nashlab: datamodules."""
