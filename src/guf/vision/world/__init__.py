"""Worlds as data and the ray-casting receptor renderer for any pose and attitude (issue 17)."""
