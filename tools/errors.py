"""Errors the CLI reports as one line with exit code 2."""


class BenchError(Exception):
    """A problem the user can fix: a bad file, an impossible option, a bus that won't open."""
