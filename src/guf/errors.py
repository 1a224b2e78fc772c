"""Errors guf raises on bad input: each names the problem in one line."""


class GufError(ValueError):
    """Base class of guf's input and model errors."""


class EnvelopeError(GufError):
    """A state or request outside the model's envelope."""


class NoTrimError(GufError):
    """No trim exists within the actuation limits."""


class ResultFolderError(GufError):
    """An output folder that cannot be written, or that holds files guf did not write (and so is not replaced)."""
