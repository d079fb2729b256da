"""Plain helper functions and constants that several test modules share (fixtures live in conftest.py)."""
