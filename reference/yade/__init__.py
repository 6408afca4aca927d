"""YADE: deck writer (``deck``, a script run by ``yade -n -x`` on the system python) and parser (``parse``)."""
