"""Vehicle files: the 14 parameters of Table 1 plus the IMU placement and noise, from TOML.

The file format is flat TOML, SI units, the names of :class:`fullcar.FullCarParams`::

    name = "paper_sedan"
    ms = 2160.0  # ... the 14 parameters of Table 1 (ms mf mr kf kr kt cf cr a b track Iy Ix zmax)
    [imu]        # optional; defaults: at the CG, realistic noise, default bias
    ex = 0.0     # forward of the CG, m
    ey = 0.0     # left of the CG, m
    ez = 0.0     # up from the CG, m
    noise = "realistic"   # or "paper" (see sim.imu)
    bias_ax = 0.05        # optional constant bias per channel: bias_ax bias_ay bias_az (m/s^2),
                          # bias_p bias_q bias_r (rad/s)

Every field is checked, against a plausible range too (:data:`PLAUSIBLE`); any problem is a
``ValueError`` naming the key, the value, the range and the file.
Parsing is the standard library's ``tomllib``; only the checks are written here.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from fullcar import FullCarParams

#: The 14 parameters of Table 1, all required in a vehicle file.
REQUIRED_KEYS = (
    "ms", "mf", "mr", "kf", "kr", "kt", "cf", "cr", "a", "b", "track", "Iy", "Ix", "zmax",
)  # fmt: skip
#: Strictly positive parameters (a and b may individually be <= 0, but a + b > 0).
POSITIVE_KEYS = ("ms", "mf", "mr", "kf", "kr", "kt", "cf", "cr", "track", "Iy", "Ix", "zmax")
IMU_POSITION_KEYS = ("ex", "ey", "ez")
BIAS_KEYS = ("bias_ax", "bias_ay", "bias_az", "bias_p", "bias_q", "bias_r")
NOISE_PROFILES = ("realistic", "paper", "none")
#: Plausible range of each parameter, (low, high, unit): from a small city car to a heavy van,
#: with room either side; a value outside is a typo or a unit slip (g for kg, mm for m), and
#: values like 1e-30 or 1e300 give meaningless or non-finite results.
PLAUSIBLE: dict[str, tuple[float, float, str]] = {
    "ms": (100.0, 10000.0, "kg"), "mf": (5.0, 500.0, "kg"), "mr": (5.0, 500.0, "kg"),
    "kf": (1e3, 1e6, "N/m"), "kr": (1e3, 1e6, "N/m"), "kt": (1e4, 5e6, "N/m"),
    "cf": (50.0, 5e4, "N s/m"), "cr": (50.0, 5e4, "N s/m"),
    "a": (-2.0, 5.0, "m"), "b": (-2.0, 5.0, "m"), "track": (0.5, 3.0, "m"),
    "Iy": (10.0, 5e4, "kg m^2"), "Ix": (5.0, 2e4, "kg m^2"), "zmax": (0.005, 0.5, "m"),
    "ex": (-5.0, 5.0, "m"), "ey": (-2.0, 2.0, "m"), "ez": (-2.0, 2.0, "m"),
}  # fmt: skip
#: Plausible wheelbase ``a + b``, m.
WHEELBASE = (0.5, 6.0)
#: Largest plausible constant IMU bias: accelerometer (m/s^2), gyroscope (rad/s).
BIAS_LIMITS = (5.0, 1.0)
#: Default constant IMU bias per channel [ax, ay, az] m/s^2 and [p, q, r] rad/s: a few mg and
#: ~0.1 deg/s, what is left of an ASM330LHH-class part's offsets after a factory trim.
DEFAULT_BIAS = (0.03, -0.02, 0.04, 1.5e-3, -1.0e-3, 0.8e-3)


@dataclass(frozen=True)
class VehicleParams:
    """A vehicle: the full-car physics, its name, and the IMU's noise and bias.

    Attributes
    ----------
    name : str
    params : fullcar.FullCarParams
        The 14 parameters of Table 1 plus the IMU placement ``ex, ey, ez`` (m from the CG).
    imu_noise : str
        Noise profile: ``"realistic"`` (ASM330LHH class), ``"paper"`` or ``"none"``.
    imu_bias : tuple of 6 float
        Constant bias of ``[ax, ay, az]`` (m/s^2) and ``[p, q, r]`` (rad/s).
    source : str
        The file it came from ("" when built in code).
    """

    name: str
    params: FullCarParams = field(default_factory=FullCarParams)
    imu_noise: str = "realistic"
    imu_bias: tuple[float, float, float, float, float, float] = DEFAULT_BIAS
    source: str = ""

    def __post_init__(self) -> None:
        if self.imu_noise not in NOISE_PROFILES:
            raise ValueError(
                f"vehicle {self.name!r}: imu noise={self.imu_noise!r}: expected one of "
                f"{', '.join(NOISE_PROFILES)}"
            )
        if len(self.imu_bias) != 6:
            raise ValueError(
                f"vehicle {self.name!r}: imu_bias={self.imu_bias!r}: expected 6 values"
            )

    def with_cg_shift(self, fraction: float) -> VehicleParams:
        """The true vehicle when its CG sits ``fraction*a`` forward and ``fraction*w`` left.

        The body and the IMU are unchanged: the IMU stays bolted where it was, so its offset
        from the true CG becomes ``ex - fraction*a``, ``ey - fraction*w``; ``a`` shrinks by
        ``fraction*a``, ``b`` grows by it, and the left wheels come ``fraction*w`` nearer the
        CG (``cg_y = fraction*w``). Inertias about the CG are kept (a load shift, not a new body).
        """
        f = float(fraction)
        if not math.isfinite(f) or not -1.0 < f < 1.0:
            raise ValueError(f"cg shift fraction={fraction!r}: expected a number in (-1, 1)")
        p = self.params
        da, dy = f * p.a, f * p.w
        shifted = p.replace(
            a=p.a - da, b=p.b + da, cg_y=p.cg_y + dy, ex=p.ex - da, ey=p.ey - dy
        )
        return VehicleParams(self.name, shifted, self.imu_noise, self.imu_bias, self.source)

    def with_noise(self, profile: str | None) -> VehicleParams:
        """A copy with another noise profile (``None`` keeps the file's)."""
        if profile is None:
            return self
        return VehicleParams(self.name, self.params, profile, self.imu_bias, self.source)


def _number(key: str, value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"vehicle file {where}: key {key!r}={value!r}: expected a finite number")
    return float(value)


def _plausible(key: str, value: float, where: str, label: str | None = None) -> None:
    lo, hi, unit = PLAUSIBLE[key]
    if not lo <= value <= hi:
        raise ValueError(f"vehicle file {where}: key {label or key!r}={value!r}: expected "
                         f"{lo:g} .. {hi:g} {unit} (a plausible road vehicle)")


def vehicle_from_dict(data: dict[str, Any], where: str = "<dict>") -> VehicleParams:
    """Check a parsed vehicle file and build the :class:`VehicleParams`.

    Raises
    ------
    ValueError
        Naming the key, its value and ``where`` for a missing, unknown, non-numeric or
        out-of-range entry.
    """
    allowed = {"name", "imu", *REQUIRED_KEYS}
    for key in data:
        if key not in allowed:
            raise ValueError(
                f"vehicle file {where}: unknown key {key!r}={data[key]!r}: expected one of "
                f"{', '.join(sorted(allowed))}"
            )
    name = data.get("name", Path(where).stem)
    if not isinstance(name, str) or not name:
        raise ValueError(f"vehicle file {where}: key 'name'={name!r}: expected a non-empty string")
    values: dict[str, float] = {}
    for key in REQUIRED_KEYS:
        if key not in data:
            raise ValueError(f"vehicle file {where}: missing key {key!r}: expected a number (SI)")
        values[key] = _number(key, data[key], where)
    for key in POSITIVE_KEYS:
        if values[key] <= 0:
            raise ValueError(f"vehicle file {where}: key {key!r}={data[key]!r}: expected > 0")
    for key in REQUIRED_KEYS:
        _plausible(key, values[key], where)
    if not WHEELBASE[0] <= values["a"] + values["b"] <= WHEELBASE[1]:
        raise ValueError(
            f"vehicle file {where}: keys 'a'={data['a']!r}, 'b'={data['b']!r}: expected "
            f"a + b > 0 (the wheelbase), {WHEELBASE[0]:g} .. {WHEELBASE[1]:g} m"
        )
    imu = data.get("imu", {})
    if not isinstance(imu, dict):
        raise ValueError(f"vehicle file {where}: key 'imu'={imu!r}: expected a table [imu]")
    imu_allowed = {*IMU_POSITION_KEYS, "noise", *BIAS_KEYS}
    for key in imu:
        if key not in imu_allowed:
            raise ValueError(
                f"vehicle file {where}: unknown key 'imu.{key}'={imu[key]!r}: expected one of "
                f"{', '.join(sorted(imu_allowed))}"
            )
    for key in IMU_POSITION_KEYS:
        values[key] = _number(f"imu.{key}", imu.get(key, 0.0), where)
        _plausible(key, values[key], where, f"imu.{key}")
    noise = imu.get("noise", "realistic")
    if noise not in NOISE_PROFILES:
        raise ValueError(
            f"vehicle file {where}: key 'imu.noise'={noise!r}: expected one of "
            f"{', '.join(NOISE_PROFILES)}"
        )
    bias = tuple(
        _number(f"imu.{key}", imu.get(key, default), where)
        for key, default in zip(BIAS_KEYS, DEFAULT_BIAS, strict=True)
    )
    for i, (key, v) in enumerate(zip(BIAS_KEYS, bias, strict=True)):
        lim, unit = (BIAS_LIMITS[0], "m/s^2") if i < 3 else (BIAS_LIMITS[1], "rad/s")
        if abs(v) > lim:
            raise ValueError(f"vehicle file {where}: key 'imu.{key}'={v!r}: expected "
                             f"-{lim:g} .. {lim:g} {unit}")
    params = FullCarParams(**values)  # checked again by fullcar
    return VehicleParams(name, params, noise, bias, where)  # type: ignore[arg-type]


def load_vehicle(path: str | Path) -> VehicleParams:
    """Load and check a vehicle TOML file.

    Raises
    ------
    FileNotFoundError
        When the file does not exist.
    ValueError
        For TOML syntax errors and every bad field (naming key, value and file).
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"vehicle file {str(path)!r} is a directory: expected a TOML file")
    if not path.is_file():
        raise FileNotFoundError(f"vehicle file {str(path)!r} not found")
    text = path.read_bytes()
    return _parse(text, str(path))


def _parse(text: bytes, where: str) -> VehicleParams:
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"vehicle file {where}: not UTF-8 text ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"vehicle file {where}: TOML syntax error: {exc}") from None
    return vehicle_from_dict(data, where)


def builtin_vehicles() -> tuple[str, ...]:
    """Names of the vehicle files shipped in ``sim/vehicles``."""
    root = resources.files("sim") / "vehicles"
    return tuple(sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml")))


def builtin_vehicle(name: str) -> VehicleParams:
    """A shipped vehicle by name (``paper_sedan``, ``light_car``, ``suv``)."""
    res = resources.files("sim") / "vehicles" / f"{name}.toml"
    if not res.is_file():
        raise ValueError(
            f"vehicle {name!r}: no such built-in vehicle: expected one of "
            f"{', '.join(builtin_vehicles())}"
        )
    return _parse(res.read_bytes(), f"sim/vehicles/{name}.toml")


def resolve_vehicle(spec: str | Path | None) -> VehicleParams:
    """A vehicle from a file path, a built-in name, or ``None`` (the default paper sedan)."""
    if spec is None:
        return default_vehicle()
    path = Path(spec)
    if path.suffix == ".toml" or path.exists():
        return load_vehicle(path)
    return builtin_vehicle(str(spec))


def default_vehicle() -> VehicleParams:
    """The paper's sedan (Table 1), from package data."""
    return builtin_vehicle("paper_sedan")
