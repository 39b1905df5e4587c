"""Vehicle files: Table 1 as the default, the shipped cars plausible, every bad field named."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import fullcar
from fullcar import FullCarParams
from sim.vehicle import (
    DEFAULT_BIAS,
    REQUIRED_KEYS,
    builtin_vehicle,
    builtin_vehicles,
    default_vehicle,
    load_vehicle,
    resolve_vehicle,
)

ROOT = Path(__file__).resolve().parents[2]
SEDAN = (ROOT / "sim" / "vehicles" / "paper_sedan.toml").read_text()


def test_default_is_table1() -> None:
    v = default_vehicle()
    assert v.name == "paper_sedan"
    assert v.params == FullCarParams()  # fullcar's defaults are Table 1
    assert v.imu_noise == "realistic"
    assert v.imu_bias == DEFAULT_BIAS
    assert set(builtin_vehicles()) >= {"paper_sedan", "light_car", "suv"}


@pytest.mark.parametrize("name", ["light_car", "suv"])
def test_shipped_cars_have_plausible_modes(name: str) -> None:
    p = builtin_vehicle(name).params
    A, _ = fullcar.continuous_model(p)
    lam = np.linalg.eigvals(A)
    f = np.sort(np.abs(lam[lam.imag > 1e-9])) / (2 * np.pi)
    zeta = -lam[lam.imag > 1e-9].real / np.abs(lam[lam.imag > 1e-9])
    assert np.all((f[:3] > 1.0) & (f[:3] < 2.2)), f  # body modes: ride frequencies
    assert np.all((f[3:] > 8.0) & (f[3:] < 16.0)), f  # wheel hop
    assert np.all((zeta > 0.1) & (zeta < 0.6)), zeta


def test_load_from_file_and_resolve(tmp_path: Path) -> None:
    path = tmp_path / "car.toml"
    path.write_text(SEDAN.replace('noise = "realistic"', 'noise = "paper"\nbias_az = 0.2'))
    v = load_vehicle(path)
    assert v.imu_noise == "paper" and v.imu_bias[2] == 0.2 and v.source == str(path)
    assert resolve_vehicle(str(path)).params == v.params
    assert resolve_vehicle("suv").name == "suv"
    assert resolve_vehicle(None).name == "paper_sedan"


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


BAD = [
    (SEDAN.replace("ms = 2160.0", "ms = -2160.0"), ["'ms'", "-2160.0", "> 0"]),
    (SEDAN.replace("kt = 200000.0", "kt = 0"), ["'kt'", "=0", "> 0"]),
    (SEDAN.replace("Ix = 946.0", "Ix = -1.0"), ["'Ix'", "-1.0"]),
    (SEDAN.replace("cf = 2460.0", 'cf = "soft"'), ["'cf'", "'soft'", "number"]),
    (SEDAN.replace("a = 1.524", "a = -1.2").replace("b = 1.156", "b = 1.0"),
     ["'a'", "-1.2", "a + b > 0"]),
    ("\n".join(ln for ln in SEDAN.splitlines() if not ln.startswith("Iy ")),
     ["missing", "'Iy'"]),
    (SEDAN.replace("zmax = 0.08", "zmax = 0.08\nkfront = 3.0"), ["unknown", "'kfront'", "3.0"]),
    (SEDAN.replace("ex = 0.0", "ex = 0.0\nexx = 1.0"), ["unknown", "imu.exx"]),
    (SEDAN.replace('noise = "realistic"', 'noise = "loud"'), ["imu.noise", "'loud'"]),
    (SEDAN.replace("ey = 0.0", "ey = true"), ["imu.ey", "True"]),
    (SEDAN.replace("ms = 2160.0", "ms = 2160.0.0"), ["TOML syntax error"]),
    (SEDAN.replace("ms = 2160.0", "ms = nan"), ["'ms'", "nan"]),
]


@pytest.mark.parametrize(("text", "parts"), BAD)
def test_bad_files_name_key_value_and_file(tmp_path: Path, text: str, parts: list[str]) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ValueError) as info:
        load_vehicle(path)
    msg = str(info.value)
    assert str(path) in msg
    for part in parts:
        assert part in msg, msg
    assert "\n" not in msg


def test_every_required_key_is_required(tmp_path: Path) -> None:
    for key in REQUIRED_KEYS:
        lines = [ln for ln in SEDAN.splitlines() if not ln.startswith(f"{key} ")]
        with pytest.raises(ValueError, match=f"missing key '{key}'"):
            load_vehicle(_write(tmp_path, "\n".join(lines)))


def test_missing_file_and_unknown_builtin(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"nope\.toml"):
        load_vehicle(tmp_path / "nope.toml")
    with pytest.raises(ValueError, match="no such built-in"):
        builtin_vehicle("tractor")


def test_cg_shift_moves_cg_keeps_imu_bolted() -> None:
    v = default_vehicle()
    s = v.with_cg_shift(0.1)
    p, q = v.params, s.params
    assert q.a == pytest.approx(0.9 * p.a) and q.b == pytest.approx(p.b + 0.1 * p.a)
    assert q.wheelbase == pytest.approx(p.wheelbase)
    assert q.cg_y == pytest.approx(0.1 * p.w)
    assert q.ex == pytest.approx(-0.1 * p.a) and q.ey == pytest.approx(-0.1 * p.w)
    # The IMU's place relative to the front axle and the car's centre line is unchanged.
    assert q.a - q.ex == pytest.approx(p.a - p.ex)
    assert q.cg_y + q.ey == pytest.approx(p.cg_y + p.ey)
    with pytest.raises(ValueError, match="cg shift"):
        v.with_cg_shift(1.5)
