"""Recipe configuration: the checks every recipe value and command-line number goes through."""
