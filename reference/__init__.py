"""reference: LIGGGHTS and YADE decks, runs and parsers for cross-checking lsdem (to come)."""
