"""Loading a user's class or factory named ``PKG.MODULE:NAME`` (``--controller``, ``--plant``).

Light on purpose (only :mod:`importlib`): ``bench sim`` imports it without the controller stack.
The module is looked up on ``sys.path`` and in the working directory (as ``python -m`` does), so
``bench simulate --controller examples.skyhook:Skyhook`` works from a checkout.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable
from typing import Any

from tools.errors import BenchError


def load_object(spec: str, option: str = "--controller") -> Callable[..., Any]:
    """The class or factory ``PKG.MODULE:NAME`` names (``BenchError`` naming ``option``)."""
    module_name, _, attr = spec.partition(":")
    if not (module_name and attr):
        raise BenchError(f"{option} {spec!r}: expected PKG.MODULE:NAME")
    if os.getcwd() not in sys.path and "" not in sys.path:
        sys.path.append(os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise BenchError(f"{option} {spec}: cannot import {module_name!r} ({exc})") from None
    obj: Any = module
    for part in attr.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            raise BenchError(f"{option} {spec}: {module_name} has no {attr!r}")
    if not callable(obj):
        raise BenchError(f"{option} {spec}: {attr!r} is not a class or factory")
    return obj
