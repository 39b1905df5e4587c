"""``bench simulate``: the JSON contract, the table, and one-line errors with exit code 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sim.metrics import METRIC_NAMES
from tools.cli import main


def _json(capsys: pytest.CaptureFixture[str], *argv: str) -> dict:
    assert main(["simulate", *argv, "--json", "-"]) == 0
    return json.loads(capsys.readouterr().out)


def test_json_bumpy_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    out = _json(capsys)
    assert {k: out[k] for k in ("road", "speed_mps", "duration_s", "vehicle", "controller")} == {
        "road": "bumpy", "speed_mps": 20.0, "duration_s": 4.3, "vehicle": "paper_sedan",
        "controller": "passive"}
    assert set(out["metrics"]) == set(METRIC_NAMES)
    assert len(out["metrics"]["rms_eta"]) == 4 and len(out["metrics"]["peak_mu"]) == 4


def test_json_iso_defaults_deterministic_and_seeded(capsys: pytest.CaptureFixture[str]) -> None:
    a = _json(capsys, "--road", "iso-C")
    assert (a["speed_mps"], a["duration_s"]) == (10.0, 10.0)
    assert _json(capsys, "--road", "iso-C") == a
    b = _json(capsys, "--road", "iso-C", "--seed", "1")
    assert b["metrics"]["rms_zddot_m"] != a["metrics"]["rms_zddot_m"]
    c = _json(capsys, "--road", "iso-A", "--speed", "15", "--duration", "2", "--vehicle", "suv")
    assert (c["vehicle"], c["speed_mps"], c["duration_s"]) == ("suv", 15.0, 2.0)


def test_table_and_json_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = tmp_path / "out.json"
    assert main(["simulate", "--json", str(path), "--imu-noise", "paper", "--rate", "1000"]) == 0
    text = capsys.readouterr().out
    assert "paper passive" in text and "RMS z''_m (m/s^2)" in text and "rms_zddot_m" not in text
    assert json.loads(path.read_text())["metrics"]["peak_mu"][3] == pytest.approx(0.78, abs=0.03)


def test_bad_vehicle_file_one_line_exit_2(capsys: pytest.CaptureFixture[str],
                                          tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    text = (Path(__file__).resolve().parents[2] / "sim/vehicles/paper_sedan.toml").read_text()
    bad.write_text(text.replace("kf = 96861.0", "kf = -5.0"))
    assert main(["simulate", "--vehicle", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'kf'" in err and "-5.0" in err and str(bad) in err
    assert main(["simulate", "--vehicle", str(tmp_path / "none.toml")]) == 2
    assert "not found" in capsys.readouterr().err


def test_controlled_run_merges_passive_oracle_and_identification(
        capsys: pytest.CaptureFixture[str]) -> None:
    out = _json(capsys, "--controller", "lqg", "--force-limit", "4000")
    assert out["controller"] == "lqg"
    for key in ("metrics", "passive_metrics", "oracle_metrics"):
        assert set(METRIC_NAMES) <= set(out[key]), key
    assert max(out["metrics"]["peak_force_n"]) <= 4000.0 + 1e-6
    assert out["metrics"]["rms_zddot_m"] < out["passive_metrics"]["rms_zddot_m"]
    ident = out["identification"]
    assert len(ident["fit_percent"]) == 3 and ident["method"] == "grey-box"
    assert "ms" in ident["parameters"]
    # the table of a controlled run prints beside the passive and oracle runs
    assert main(["simulate", "--controller", "lqg", "--duration", "1"]) == 0
    table = capsys.readouterr().out
    assert "oracle" in table and "paper ratio" in table


def test_cg_shift_option(capsys: pytest.CaptureFixture[str]) -> None:
    a = _json(capsys)
    b = _json(capsys, "--cg-shift", "0.1")
    assert b["metrics"]["rms_zddot_m"] != a["metrics"]["rms_zddot_m"]


def test_saved_model_runs_the_road_test_without_identifying(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    from controller.excitation import multisine_plan
    from controller.session import ControllerSession, SessionConfig
    from sim.metrics import trace_metrics
    from sim.plant import Plant
    from tools.cmd_simulate import build_road, build_vehicle
    from tools.offline import road_test, run_campaign

    vehicle = build_vehicle(None)
    session = ControllerSession(SessionConfig(nominal=vehicle.params),
                                multisine_plan(500.0, n_periods=2))
    run_campaign(session, Plant(vehicle, seed=4))
    model = tmp_path / "model.npz"
    session.save_model(model)
    out = _json(capsys, "--model", str(model), "--seed", "2", "--duration", "1")
    assert out["controller"] == "lqg" and out["identification"]["model"] == str(model)
    # the session that saved the model, on the same road and seed, gives the same metrics
    plant = Plant(vehicle, seed=2)
    trace, _ = road_test(session, plant, build_road("bumpy", None, 1.0, vehicle, 500.0, 2))
    want = trace_metrics(trace, plant.params, 500.0)
    assert out["metrics"] == json.loads(json.dumps(want))
    assert out["passive_metrics"] == _json(capsys, "--seed", "2", "--duration", "1")["metrics"]
    assert out["metrics"]["rms_zddot_m"] < 0.7 * out["passive_metrics"]["rms_zddot_m"]
    assert main(["simulate", "--model", str(model), "--rate", "1000"]) == 2
    assert "500.0 Hz: expected 1000.0 Hz" in capsys.readouterr().err
    assert main(["simulate", "--model", str(tmp_path / "none.npz")]) == 2
    assert main(["simulate", "--model", str(model), "--controller", "preview-lqg"]) == 2
