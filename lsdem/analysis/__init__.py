"""The paper's measures (Section 3, Eqs. 13-15; Section 4) computed from run folders.

``measures`` holds array functions (each tested against a known answer),
``figures`` the PNG plots, ``analyze`` reads a run folder (DESIGN.md §5) and
writes ``RUN/analysis/``.
"""
