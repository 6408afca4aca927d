"""reference: LIGGGHTS and YADE input decks, runs and dump parsers for cross-checking lsdem.

Modules: ``mapping`` (lsdem's Table 1 parameters -> engine parameters, the restitution
map by ODE), ``geometry`` (the drum as a triangle mesh, STL), ``packing`` (lsdem's own
seeded initial packing), ``liggghts`` and ``yade`` (deck writers and dump parsers),
``engines`` (finding and running the binaries), ``runfolder`` (writing the run-folder
layout of DESIGN.md §5), ``compare`` (measures side by side) and ``cli`` (``lsdem reference``).
"""

from .errors import ReferenceError

__all__ = ["ReferenceError"]
