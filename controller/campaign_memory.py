"""The memory a multisine campaign needs, checked before anything is allocated.

The controller session holds the whole campaign's input tables (8 model inputs and 4 post
displacements per tick, float64: 96 bytes a sample); building them peaks at ~168 bytes a
sample (178 with the fixed part of a 10-period campaign; :mod:`tracemalloc` at 2000 Hz, 10 to
400 periods). The FRF estimate keeps one period at a time. So the memory grows with
``rate x periods``: at 2000 Hz, 100,000 periods would need over 250 GB.
:func:`check_campaign_memory` refuses a campaign whose tables would exceed
:data:`MAX_CAMPAIGN_BYTES`, naming the largest period count that fits.
"""

from __future__ import annotations

#: Peak bytes per campaign sample while the session builds its tables (measured, with room).
BYTES_PER_SAMPLE = 192
#: The most memory a campaign's tables may take, bytes (2 GiB).
MAX_CAMPAIGN_BYTES = 2 << 30


def campaign_samples(rate_hz: float, n_periods: int, *, period_s: float = 8.192,
                     lead_in_s: float = 7.5, calibration_s: float = 2.0,
                     n_blocks: int = 1) -> int:
    """Ticks of a multisine campaign (calibration, then per block a lead-in and the periods),
    as :func:`controller.excitation.multisine_plan` counts them."""
    n = round(period_s * rate_hz)
    lead = round(max(lead_in_s, 0.0) * rate_hz)
    n_cal = round(max(calibration_s, 0.0) * rate_hz)
    return n_cal + n_blocks * (lead + int(n_periods) * n)


def max_periods(rate_hz: float, *, period_s: float = 8.192, lead_in_s: float = 7.5,
                calibration_s: float = 2.0, n_blocks: int = 1) -> int:
    """The largest period count whose campaign fits in :data:`MAX_CAMPAIGN_BYTES`."""
    fixed = campaign_samples(rate_hz, 0, period_s=period_s, lead_in_s=lead_in_s,
                             calibration_s=calibration_s, n_blocks=n_blocks)
    per_period = n_blocks * round(period_s * rate_hz)
    return max(0, (MAX_CAMPAIGN_BYTES // BYTES_PER_SAMPLE - fixed) // max(per_period, 1))


def check_campaign_memory(rate_hz: float, n_periods: int, what: str = "n_periods", *,
                          period_s: float = 8.192, lead_in_s: float = 7.5,
                          calibration_s: float = 2.0, n_blocks: int = 1) -> None:
    """ValueError naming ``what`` and the limit when the campaign would not fit in memory."""
    plan = {"period_s": period_s, "lead_in_s": lead_in_s, "calibration_s": calibration_s}
    need = campaign_samples(rate_hz, n_periods, n_blocks=n_blocks, **plan) * BYTES_PER_SAMPLE
    if need > MAX_CAMPAIGN_BYTES:
        top = max_periods(rate_hz, n_blocks=n_blocks, **plan)
        raise ValueError(f"{what} {n_periods}: at {rate_hz:g} Hz the campaign would need "
                         f"~{need / 1e9:.3g} GB of memory: expected at most {top} periods (the "
                         f"limit is {MAX_CAMPAIGN_BYTES / (1 << 30):g} GiB)")
