"""Physical parameters of the 7-DOF full-car model (Attia et al. 2018, Table 1).

All values in SI units. The IMU placement (``ex``, ``ey``, ``ez``: forward, left, up from the
sprung mass's centre of gravity, m) belongs here too, because the IMU's lever arm is part of
what a grey-box identification fits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

#: The parameters that must be strictly positive.
POSITIVE = ("ms", "mf", "mr", "kf", "kr", "kt", "cf", "cr", "track", "Iy", "Ix", "zmax")

#: Largest force change of an actuator, N/s: 5 kN in 20 ms, an electro-hydraulic
#: active-suspension actuator's order (a 2 kN amplitude at 20 Hz). The plant's actuators apply
#: it and the controller's commands respect it (the force it assumes is the force applied).
ACTUATOR_RATE_LIMIT = 2.5e5


@dataclass(frozen=True)
class FullCarParams:
    """Parameters of the linear full-car model.

    Attributes
    ----------
    ms, mf, mr : float
        Sprung mass, front and rear unsprung mass (each wheel), kg.
    kf, kr, kt : float
        Front and rear suspension spring and tyre stiffness, N/m.
    cf, cr : float
        Front and rear damper coefficients, N s/m.
    a, b : float
        Distance from the CG to the front and rear axle, m (``a + b`` is the wheelbase).
    track : float
        Wheel track ``2 w``, m.
    Iy, Ix : float
        Pitch and roll moments of inertia of the sprung mass about its CG, kg m^2.
    zmax : float
        Rattle space (suspension deflection limit), m.
    ex, ey, ez : float
        IMU position relative to the CG: forward, left, up, m.
    cg_y : float
        Lateral offset of the CG to the left of the track's centre line, m (default 0: the
        symmetric car of the paper). The left wheels are then ``w - cg_y`` to the left of the
        CG and the right wheels ``w + cg_y`` to its right (see :attr:`w_left`, :attr:`w_right`).
    """

    ms: float = 2160.0
    mf: float = 85.0
    mr: float = 60.0
    kf: float = 96861.0
    kr: float = 52310.0
    kt: float = 200000.0
    cf: float = 2460.0
    cr: float = 2281.0
    a: float = 1.524
    b: float = 1.156
    track: float = 1.450
    Iy: float = 4140.0
    Ix: float = 946.0
    zmax: float = 0.08
    ex: float = 0.0
    ey: float = 0.0
    ez: float = 0.0
    cg_y: float = 0.0

    def __post_init__(self) -> None:
        check_params(self)

    @property
    def w(self) -> float:
        """Half track, m."""
        return 0.5 * self.track

    @property
    def w_left(self) -> float:
        """Lateral arm of the left wheels from the CG, m (``w - cg_y``)."""
        return 0.5 * self.track - self.cg_y

    @property
    def w_right(self) -> float:
        """Lateral arm of the right wheels from the CG, m (``w + cg_y``)."""
        return 0.5 * self.track + self.cg_y

    @property
    def wheelbase(self) -> float:
        """Wheelbase ``a + b``, m."""
        return self.a + self.b

    def static_wheel_loads(self, g: float = 9.81) -> tuple[float, float, float, float]:
        """Static tyre loads FL, FR, RL, RR, N (the denominators of the paper's eta_i).

        ``g*(b*ms/(2(a+b)) + mf)`` front and ``g*(a*ms/(2(a+b)) + mr)`` rear for the symmetric
        car; with a lateral CG offset the axle's sprung load splits ``w_right : w_left``
        (moment balance about the CG), left getting ``w_right / track`` of it.
        """
        front_axle = g * self.b * self.ms / self.wheelbase
        rear_axle = g * self.a * self.ms / self.wheelbase
        left = self.w_right / self.track
        right = self.w_left / self.track
        return (
            front_axle * left + g * self.mf,
            front_axle * right + g * self.mf,
            rear_axle * left + g * self.mr,
            rear_axle * right + g * self.mr,
        )

    def replace(self, **changes: float) -> FullCarParams:
        """A copy with some fields changed (checked again)."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        """All fields by name."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


def param_names() -> tuple[str, ...]:
    """Names of all fields of :class:`FullCarParams`, in declaration order."""
    return tuple(f.name for f in fields(FullCarParams))


def check_params(p: FullCarParams, source: str = "") -> None:
    """Raise ``ValueError`` naming the field, its value and what was expected.

    Parameters
    ----------
    p : FullCarParams
        The parameters to check.
    source : str
        Where they came from (a file name), added to the message when given.
    """
    where = f" in {source}" if source else ""
    for f in fields(p):
        value = getattr(p, f.name)
        numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not numeric or not math.isfinite(value):
            raise ValueError(
                f"vehicle parameter {f.name!r}={value!r}{where}: expected a finite number"
            )
    for name in POSITIVE:
        value = getattr(p, name)
        if value <= 0:
            raise ValueError(f"vehicle parameter {name!r}={value!r}{where}: expected a value > 0")
    if p.a + p.b <= 0:
        raise ValueError(
            f"vehicle parameters a={p.a!r}, b={p.b!r}{where}: expected a + b > 0 (the wheelbase)"
        )
    if not abs(p.cg_y) < 0.5 * p.track:
        raise ValueError(
            f"vehicle parameter 'cg_y'={p.cg_y!r}{where}: expected |cg_y| < track/2 "
            f"= {0.5 * p.track!r}"
        )
