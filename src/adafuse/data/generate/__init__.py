"""Synthetic dataset generation (``adafuse generate``): motion, bodies, scenes, rigs, rendering, labels."""
