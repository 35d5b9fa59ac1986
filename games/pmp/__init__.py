"""Pontryagin (PMP) boundary-value ground truth for any game in games/."""
