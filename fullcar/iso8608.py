"""ISO 8608 road-roughness classes: the standard's constants, shared by the plant's random
roads (``sim.roads``) and the controller's design road (``controller.design_loop``)."""

from __future__ import annotations

#: The road classes, smoothest first.
ISO_CLASSES = "ABCDEFGH"
#: Reference spatial frequency, cycle/m.
N0 = 0.1
#: Spatial-frequency band of the generated roads, cycle/m.
ISO_BAND = (0.011, 2.83)


def iso_gd_n0(road_class: str) -> float:
    """Geometric-mean ``Gd(n0)`` of an ISO 8608 class A-H, m^3: ``16e-6 * 4**index``."""
    c = road_class.upper()
    if len(c) != 1 or c not in ISO_CLASSES:
        raise ValueError(f"ISO 8608 road class {road_class!r}: expected one of A-H")
    return 16e-6 * 4.0 ** ISO_CLASSES.index(c)
