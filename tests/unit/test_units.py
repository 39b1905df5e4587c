"""Printed metric tables label every row with what it is and its unit."""

from __future__ import annotations

from fullcar.paper import PAPER_ACTIVE, PAPER_PASSIVE
from sim.metrics import METRIC_NAMES
from tools.summary import table2_rows
from tools.units import METRIC_LABELS, metric_label


def test_every_metric_has_a_label_with_a_unit() -> None:
    assert set(METRIC_NAMES) == set(METRIC_LABELS)
    assert all(unit for _, unit in METRIC_LABELS.values())
    assert metric_label("peak_zddot_m") == "peak z''_m (m/s^2)"
    assert metric_label("rms_eta", 0) == metric_label("rms_eta[1]") == \
        "RMS eta1 FL (dyn/static load)"
    assert metric_label("peak_force_n[4]") == "peak F4 RR (N)"
    assert metric_label("not_a_metric") == "not_a_metric"


def test_run_table_rows_carry_units() -> None:
    summary = {"roads": {"bumpy": {"passive": PAPER_PASSIVE["bumpy"]}},
               "paper": {"passive": PAPER_PASSIVE, "active": PAPER_ACTIVE}}
    labels = [row[0] for row in table2_rows(summary, "bumpy")]
    assert all(label.endswith(")") and " (" in label for label in labels), labels
    assert "peak_zddot_m" not in " ".join(labels)
