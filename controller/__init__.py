"""The controller side: the public API a user implements, and the bench's own controllers.

The API (:mod:`controller.api`): :class:`Controller` (the protocol), :class:`ControllerSetup`
(what a factory is told), :class:`Command`, :func:`as_command`, and :class:`Passive`. The
built-in LQG (:class:`~controller.lqg_controller.LqgController`, factories ``lqg`` and
``preview_lqg``) is imported on first use: it pulls in scipy and python-control.
"""

from __future__ import annotations

from typing import Any

from controller.api import Command, Controller, ControllerSetup, Passive, as_command

__all__ = ["Command", "Controller", "ControllerSetup", "LqgController", "Passive", "as_command",
           "lqg", "preview_lqg"]


def __getattr__(name: str) -> Any:
    if name in ("LqgController", "lqg", "preview_lqg"):
        from controller import lqg_controller

        return getattr(lqg_controller, name)
    raise AttributeError(f"module 'controller' has no attribute {name!r}")
