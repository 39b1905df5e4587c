"""Controller names: what ``--controller`` of ``bench control``, ``simulate`` and ``run`` takes.

:data:`CONTROLLERS` is the one registry of built-in names: name -> factory, a callable
``factory(setup) -> Controller`` (:mod:`controller.api`). Add a built-in by adding a line here.
A factory that needs the truth (an offline design: the true model, the road ahead) is given an
:class:`OfflineSetup` by ``bench simulate`` and raises :class:`BenchError` on a plain
:class:`~controller.api.ControllerSetup` (a bus node has no truth).

Besides these names, ``--controller`` takes:

- a name an installed package registers in the entry-point group ``suspension_bench.controllers``
  (the way python-can finds interfaces in ``can.interface``)::

      [project.entry-points."suspension_bench.controllers"]
      skyhook = "my_package.skyhook:Skyhook"

- ``PKG.MODULE:NAME``: a class or factory imported from any module on the path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

from controller.api import Controller, ControllerSetup, Passive
from controller.lookahead import lookahead
from controller.lqg_controller import lqg, preview_lqg
from tools.errors import BenchError
from tools.plugins import load_object

Factory = Callable[[ControllerSetup], Any]
ENTRY_POINT_GROUP = "suspension_bench.controllers"

#: Built-in controller names -> factories.
CONTROLLERS: dict[str, Factory] = {
    "passive": Passive,
    "lqg": lqg,
    "preview-lqg": preview_lqg,
    "lookahead": lookahead,
}


@dataclass(frozen=True)
class OfflineSetup(ControllerSetup):
    """A setup with the truth, for designs only an offline run can make (``bench simulate``).

    Attributes
    ----------
    plant : sim.plant.Plant or None
        The true vehicle being simulated (read-only for a controller).
    road : sim.roads.Road or None
        The road of the run.
    """

    plant: Any = None
    road: Any = None


def registered() -> dict[str, str]:
    """Every name ``--controller`` knows -> its origin (``built-in`` or the entry point)."""
    out = dict.fromkeys(CONTROLLERS, "built-in")
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        out.setdefault(ep.name, ep.value)
    return out


def factory(spec: str) -> Factory:
    """The factory of a built-in name, a registered name or ``PKG.MODULE:NAME``.

    Raises
    ------
    BenchError
        Unknown name, module that does not import, or no such attribute.
    """
    if spec in CONTROLLERS:
        return CONTROLLERS[spec]
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == spec:
            return load_object(ep.value)
    if ":" in spec:
        return load_object(spec)
    raise BenchError(f"--controller {spec!r}: expected one of {', '.join(registered())} "
                     "or PKG.MODULE:CLASS")


def make_controller(spec: str, setup: ControllerSetup) -> Controller:
    """Build the controller ``spec`` names for ``setup``.

    Raises
    ------
    BenchError
        Unknown ``spec``, or what it builds lacks ``new_sequence``, ``on_sample`` or
        ``on_missing``.
    ValueError
        The factory refused the setup (its message says why).
    """
    made = factory(spec)(setup)
    if not isinstance(made, Controller):
        missing = [m for m in ("new_sequence", "on_sample", "on_missing")
                   if not callable(getattr(made, m, None))]
        raise BenchError(f"--controller {spec}: {type(made).__name__} lacks {', '.join(missing)} "
                         "(expected the controller.api.Controller methods)")
    return made
