"""Teaching aids: the ghost, the split update, colours (aids.py), forward noising (forward_noising.py)."""
