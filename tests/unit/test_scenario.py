"""Scenario files: parsing with one-line errors, verdicts per road test, JUnit XML."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

from tools.errors import BenchError
from tools.scenario import load_scenario, verdicts, write_junit

ROOT = Path(__file__).resolve().parents[2]
GOOD = """
name = "t"
[[step]]
kind = "campaign"
periods = 2
[[step]]
name = "p"
kind = "road_test"
road = "bumpy"
mode = "passive"
[[step]]
name = "a"
kind = "road_test"
road = "bumpy"
pass.rms_zddot_m = { ratio_max = 0.5 }
pass.peak_mu = { max = 1.0 }
"""


def _file(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


def test_shipped_scenarios_parse() -> None:
    for name in ("smoke", "paper"):
        s = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        assert s.name == name and s.steps[0].kind == "campaign"
        assert [t.mode for t in s.road_tests][:2] == ["passive", "active"]


def test_defaults_and_criteria(tmp_path: Path) -> None:
    s = load_scenario(_file(tmp_path, GOOD))
    a = s.road_tests[1]
    assert (a.speed, a.duration, a.seed, a.mode) == (20.0, 4.3, 0, "active")
    assert a.criteria == {"rms_zddot_m": {"ratio_max": 0.5}, "peak_mu": {"max": 1.0}}


@pytest.mark.parametrize(("edit", "message"), [
    (('road = "bumpy"\npass', 'road = "moon"\npass'), "road = 'moon': expected one of bumpy"),
    (('kind = "campaign"', 'kind = "warmup"'), "kind = 'warmup': expected one of"),
    (("periods = 2", "periods = 1"), "periods = 1: expected an integer >= 2"),
    (("rms_zddot_m = {", "rms_zz = {"), "pass.rms_zz: expected a metric of"),
    (("ratio_max = 0.5", "below = 0.5"), "expected a table of min, max, ratio_max"),
    (('mode = "passive"', 'mode = "passive"\nspeed = -3'), "speed = -3: expected a number > 0"),
    (('mode = "passive"', 'mode = "off"'), "mode = 'off'"),
    (('name = "p"', 'name = "p"\ncolour = 1'), "unknown key(s) ['colour']"),
    (('mode = "passive"', 'mode = "active"'), "ratio_max needs a passive step on bumpy"),
    (("pass.peak_mu", "pass.integrity = 1\npass.peak_mu"), "pass.integrity = 1: expected true"),
])
def test_bad_files_name_the_step_and_what_was_expected(tmp_path: Path, edit: tuple[str, str],
                                                        message: str) -> None:
    with pytest.raises(BenchError) as err:
        load_scenario(_file(tmp_path, GOOD.replace(*edit, 1)))
    text = str(err.value)
    assert message in text and " step " in text and "\n" not in text


def test_not_toml_and_no_steps(tmp_path: Path) -> None:
    with pytest.raises(BenchError, match="not a TOML file"):
        load_scenario(_file(tmp_path, "[[step]\n"))
    with pytest.raises(BenchError, match="at least one \\[\\[step\\]\\]"):
        load_scenario(_file(tmp_path, 'name = "x"\n'))
    with pytest.raises(BenchError, match="not found"):
        load_scenario(tmp_path / "none.toml")


def test_verdicts_and_junit(tmp_path: Path) -> None:
    s = load_scenario(_file(tmp_path, GOOD))
    passive = {"rms_zddot_m": 1.5, "peak_mu": [0.3, 0.2, 0.7, 0.8]}
    good = {"rms_zddot_m": 0.6, "peak_mu": [0.5, 0.5, 0.9, 0.9]}
    bad = {"rms_zddot_m": 0.9, "peak_mu": [0.5, 0.5, 1.2, 0.9]}
    ok = verdicts(s, [passive, good])
    assert [r["passed"] for r in ok] == [True, True]
    assert ok[1]["checks"][0] == "rms_zddot_m ratio_max 0.5: 0.4 pass"
    failed = verdicts(s, [passive, bad])
    assert failed[1]["passed"] is False
    assert failed[1]["checks"] == ["rms_zddot_m ratio_max 0.5: 0.6 FAIL",
                                   "peak_mu max 1: 0.5, 0.5, 1.2, 0.9 FAIL"]
    assert verdicts(s, [passive, None])[1]["passed"] is False
    out = tmp_path / "junit.xml"
    write_junit(out, s, failed, 12.5)
    suite = ET.parse(out).getroot()
    assert suite.get("tests") == "2" and suite.get("failures") == "1"
    case = suite.findall("testcase")[1]
    assert case.get("name") == "a" and "peak_mu max 1" in case.find("failure").get("message")


def test_an_invalid_integrity_record_fails_the_test_unless_the_step_waives_it(
        tmp_path: Path) -> None:
    s = load_scenario(_file(tmp_path, GOOD))
    assert [t.integrity for t in s.road_tests] == [True, True]
    passive = {"rms_zddot_m": 1.5, "peak_mu": [0.3, 0.2, 0.7, 0.8]}
    good = {"rms_zddot_m": 0.6, "peak_mu": [0.5, 0.5, 0.9, 0.9]}
    valid = {"valid": True, "ticks": 2150, "fallbacks": 0, "deadline_misses": 0}
    late = {"valid": False, "ticks": 2000, "fallbacks": 4, "deadline_misses": 10}
    res = verdicts(s, [passive, good], [valid, late])
    assert [r["passed"] for r in res] == [True, False]
    assert res[0]["checks"] == ["integrity: valid pass"]
    assert res[1]["checks"][0] == ("integrity: INVALID (4 actuator fallbacks; 10 deadline "
                                   "misses in 2000 ticks) FAIL")
    assert res[1]["integrity"] == late
    # our plant kept no record of a test: not vouched for; the plant is the device: not judged
    assert verdicts(s, [passive, good], [valid, None])[1]["passed"] is False
    assert [r["passed"] for r in verdicts(s, [passive, good], None)] == [True, True]
    waived = load_scenario(_file(tmp_path, GOOD.replace("pass.peak_mu",
                                                         "pass.integrity = false\npass.peak_mu")))
    assert waived.road_tests[1].integrity is False
    assert [r["passed"] for r in verdicts(waived, [passive, good], [valid, late])] == [True, True]


def test_bench_test_bad_file_is_exit_2(tmp_path: Path) -> None:
    bad = _file(tmp_path, GOOD.replace('kind = "campaign"', 'kind = "warmup"'))
    out = subprocess.run([sys.executable, "-m", "tools.cli", "test", str(bad)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert "kind = 'warmup'" in out.stderr
