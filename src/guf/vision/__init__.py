"""The fly's vision: compound eye, scenes, rendering, motion detectors."""
