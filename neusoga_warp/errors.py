"""One exception type for every user-facing failure.

The CLI prints ``str(error)`` on one line and exits non-zero; the Python API
lets it propagate.  It subclasses ``ValueError`` so callers that expect the
scikit-image convention (bad input -> ValueError) keep working.
"""


class NeusogaError(ValueError):
    """A problem with the user's input, parameters or environment."""


class BackendUnavailable(NeusogaError):
    """An optional backend or device was asked for but is not usable here."""
