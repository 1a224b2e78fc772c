"""Offline design: the stroke-averaged model, trim and linearisation, the controller design."""
