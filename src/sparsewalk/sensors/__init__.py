"""Exteroceptive sensors: ground-truth heightmaps (depth comes with the depth issue)."""
