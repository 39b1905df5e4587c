"""A campaign's memory is bounded: counted before allocation, refused up front when too big.

``bench run --rate 2000 --campaign-periods 100000`` grew the controller to 11.6 GB before it
died; now the option is refused in one line naming it and the limit.
"""

from __future__ import annotations

import tracemalloc

import pytest

from controller.campaign_memory import (
    BYTES_PER_SAMPLE,
    MAX_CAMPAIGN_BYTES,
    campaign_samples,
    check_campaign_memory,
    max_periods,
)
from controller.excitation import multisine_plan
from controller.session import ControllerSession, SessionConfig
from sim.vehicle import resolve_vehicle
from tools.cli import main


@pytest.mark.parametrize(("rate", "periods"), [(500.0, 2), (500.0, 6), (1234.0, 3), (2000.0, 9)])
def test_sample_count_is_the_plans(rate: float, periods: int) -> None:
    assert campaign_samples(rate, periods) == multisine_plan(rate, n_periods=periods).n_samples


def test_measured_peak_is_inside_the_estimate() -> None:
    rate, periods = 2000.0, 12
    tracemalloc.start()
    try:
        plan = multisine_plan(rate, n_periods=periods)
        ControllerSession(SessionConfig(rate_hz=rate, nominal=resolve_vehicle(None).params),
                          plan).start()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak <= BYTES_PER_SAMPLE * plan.n_samples
    assert peak >= 0.5 * BYTES_PER_SAMPLE * plan.n_samples  # the estimate is not far off


def test_the_largest_campaign_that_fits_is_allowed_and_one_more_is_not() -> None:
    top = max_periods(2000.0)
    assert campaign_samples(2000.0, top) * BYTES_PER_SAMPLE <= MAX_CAMPAIGN_BYTES
    check_campaign_memory(2000.0, top)
    with pytest.raises(ValueError, match=rf"n_periods {top + 1}: .*at most {top} periods"):
        check_campaign_memory(2000.0, top + 1)
    with pytest.raises(ValueError, match="n_periods"):
        multisine_plan(2000.0, n_periods=100_000)  # refused before any table is made


@pytest.mark.parametrize("command", [
    ["run", "-i", "virtual", "--start-timeout", "1"],
    ["control", "-i", "virtual", "--plant-timeout", "1"],
])
def test_cli_refuses_a_campaign_too_big_for_memory(command: list[str], tmp_path,  # type: ignore[no-untyped-def]
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    out = ["--out", str(tmp_path / "run")] if command[0] == "run" else []
    rc = main([*command, *out, "--rate", "2000", "--campaign-periods", "100000"])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert rc == 2 and len(lines) == 1, err
    assert "--campaign-periods 100000" in lines[0] and "2 GiB" in lines[0]
    assert f"at most {max_periods(2000.0)} periods" in lines[0]
    assert not (tmp_path / "run").exists()
