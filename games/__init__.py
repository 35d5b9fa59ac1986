"""Domain core: differential games and their Pontryagin ground truth (numpy/scipy; torch optional)."""
