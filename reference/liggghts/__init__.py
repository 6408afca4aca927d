"""LIGGGHTS: deck writer (``deck``) and dump parser (``parse``)."""
