"""guf: a Python Grand Unified Fly for closed-loop fruit-fly flight."""
from guf._version import __version__

__all__ = ["__version__"]
