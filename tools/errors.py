"""Errors the CLI reports as one line with exit code 2: the project's root, :class:`BenchError`.

Defined in :mod:`bridge.errors` (the package everything else depends on) and re-exported here.
"""

from bridge.errors import BenchError

__all__ = ["BenchError"]
