"""The one error type of the reference harness."""


class ReferenceError(ValueError):
    """A user error of ``lsdem reference ...``: a one-line message naming the file,
    line or key at fault (``lsdem`` maps it to exit status 2)."""

    def __init__(self, message):
        message = " ".join(str(message).split())  # always one line
        super().__init__(message)
