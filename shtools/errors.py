"""Errors the shape pipeline raises for bad input.

Every error names where the problem is (file and line, or key) so that the
command-line tools can print one clear line and exit with status 2.
"""


class ShapeError(ValueError):
    """A shape that cannot be used (not star-shaped, degenerate, bad parameters)."""


class ShapeFileError(ShapeError):
    """A malformed shape, spec or template file.

    Parameters
    ----------
    path : str
        The offending file.
    message : str
        What is wrong.
    line : int, optional
        1-based line number in ``path`` where the problem was found.
    """

    def __init__(self, path, message, line=None):
        self.path = str(path)
        self.line = line
        self.reason = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")
