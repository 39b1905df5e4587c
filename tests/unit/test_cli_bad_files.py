"""Bad model files, implausible vehicles and over-long path names: one line, exit code 2.

A truncated ``model.npz`` was a ``zipfile.BadZipFile`` traceback (and an empty run folder), NaN
or a gain x1e6 was accepted and killed the controller mid-test, ``ms = 1e-30`` gave Table 2
values of 1e45 with exit 0, and a 256-character file name an ``OSError`` traceback. Runs
``tools.cli.main`` in-process (commands that would open a bus get ``-i virtual``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.excitation import multisine_plan
from controller.model_file import load_model_file
from controller.session import ControllerSession, SessionConfig
from sim.plant import Plant
from sim.vehicle import PLAUSIBLE, resolve_vehicle
from tools.cli import main
from tools.offline import run_campaign

ROOT = Path(__file__).resolve().parents[2]
SEDAN = (ROOT / "sim" / "vehicles" / "paper_sedan.toml").read_text()
LONG = "x" * 256


@pytest.fixture(scope="module")
def d(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A good model from a short offline campaign and damaged copies of it."""
    root = tmp_path_factory.mktemp("bad-files")
    vehicle = resolve_vehicle(None)
    session = ControllerSession(SessionConfig(nominal=vehicle.params),
                                multisine_plan(500.0, n_periods=2))
    run_campaign(session, Plant(vehicle, seed=1))
    good = session.save_model(root / "good.npz")
    data = good.read_bytes()
    (root / "cut.npz").write_bytes(data[: len(data) // 2])
    with np.load(good) as z:
        arrays = {k: np.array(z[k]) for k in z.files}

    def variant(name: str, **change: np.ndarray) -> None:
        np.savez(root / f"{name}.npz", **{**arrays, **change})

    K = arrays["K"]
    variant("nan_k", K=np.where(np.arange(K.size).reshape(K.shape) == 3, np.nan, K))
    variant("huge_k", K=K * 1e6)
    variant("shape_k", K=K[:, :-1])
    variant("bad_limit", force_limit=np.array(-5.0))
    variant("unstable_kf", kf_L=arrays["kf_L"] * 50.0)
    (root / "no_k.npz").write_bytes(b"")
    no_k = {k: v for k, v in arrays.items() if k != "K"}
    np.savez(root / "no_k.npz", **no_k)
    for key, value in (("ms", "1e-30"), ("a", "1e300"), ("kt", "1e300"), ("zmax", "3.0")):
        lines = [f"{key} = {value}" if ln.startswith(f"{key} ") else ln
                 for ln in SEDAN.splitlines()]
        (root / f"v_{key}.toml").write_text("\n".join(lines) + "\n")
    return root


def bad(capsys: pytest.CaptureFixture[str], argv: list[str], *needles: str) -> str:
    rc = main(argv)
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert rc == 2, (argv, cap.err)
    assert "Traceback" not in cap.err + cap.out
    assert len(lines) == 1, cap.err
    for needle in needles:
        assert needle.lower() in lines[0].lower(), (needle, lines[0])
    return lines[0]


def test_a_good_model_passes(d: Path) -> None:
    z = load_model_file(d / "good.npz")
    A, Bf, K = z["kf_A"], z["kf_Bf"], z["K"]
    assert np.max(np.abs(np.linalg.eigvals(A - Bf @ K))) < 1.0


@pytest.mark.parametrize(("name", "needles"), [
    ("cut", ("cut.npz", "not a model file")),
    ("nan_k", ("K", "NaN")),
    ("huge_k", ("state feedback", "unstable", "spectral radius")),
    ("shape_k", ("K of shape", "expected (4,")),
    ("bad_limit", ("force_limit",)),
    ("unstable_kf", ("Kalman predictor", "unstable")),
    ("no_k", ("missing 'K'",)),
])
@pytest.mark.parametrize("command", ["control", "run"])
def test_bad_model_is_refused_at_load(d: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                      name: str, needles: tuple[str, ...], command: str) -> None:
    out = tmp_path / "run"
    argv = (["control", "-i", "virtual", "--plant-timeout", "1"] if command == "control" else
            ["run", "-i", "virtual", "--start-timeout", "1", "--out", str(out)])
    bad(capsys, [*argv, "--model", str(d / f"{name}.npz")], "--model", *needles)
    assert not out.exists()  # no empty run folder left behind


@pytest.mark.parametrize("key", ["ms", "a", "kt", "zmax"])
def test_implausible_vehicle_names_the_range(d: Path, capsys: pytest.CaptureFixture[str],
                                             key: str) -> None:
    lo, hi, unit = PLAUSIBLE[key]
    line = bad(capsys, ["simulate", "--vehicle", str(d / f"v_{key}.toml")], f"'{key}'",
               f"{lo:g} .. {hi:g} {unit}")
    assert "plausible" in line


@pytest.mark.parametrize("argv", [
    ["run", "-i", "virtual", "--start-timeout", "1", "--out", "{t}/" + LONG],
    ["run", "-i", "virtual", "--start-timeout", "1", "--out", "{t}/" + LONG + "/sub"],
    ["simulate", "--json", "{t}/" + LONG + ".json"],
    ["sim", "-i", "virtual", "--duration", "1", "--mcap", "{t}/" + LONG + ".mcap"],
    ["control", "-i", "virtual", "--plant-timeout", "1", "--stats", "{t}/" + LONG],
])
def test_over_long_path_names_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           argv: list[str]) -> None:
    bad(capsys, [a.replace("{t}", str(tmp_path)) for a in argv], "255", "too long")
    assert list(tmp_path.iterdir()) == []
