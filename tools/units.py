"""Row labels with units for the metrics tables (``bench run``, ``bench simulate``, the report).

The metric keys of :func:`sim.metrics.compute_metrics` (``peak_zddot_m``, ``rms_eta``...) are
names for programs; a printed table shows what each one is and its unit. Ratios have the unit
``1``; eta (dynamic tyre load over the static load) and mu (suspension deflection over the
rattle space ``zmax``) are ratios by definition.
"""

from __future__ import annotations

from bridge.protocol import CORNERS

#: metric key -> (label, unit); per-corner metrics get the corner number and name appended
METRIC_LABELS: dict[str, tuple[str, str]] = {
    "peak_zddot_m": ("peak z''_m", "m/s^2"),
    "rms_zddot_m": ("RMS z''_m", "m/s^2"),
    "peak_thetaddot": ("peak theta''", "rad/s^2"),
    "rms_thetaddot": ("RMS theta''", "rad/s^2"),
    "peak_phiddot": ("peak phi''", "rad/s^2"),
    "rms_phiddot": ("RMS phi''", "rad/s^2"),
    "rms_eta": ("RMS eta", "dyn/static load"),
    "peak_mu": ("peak mu", "defl/zmax"),
    "iso2631_wk_rms": ("ISO 2631-1 Wk RMS", "m/s^2"),
    "peak_force_n": ("peak F", "N"),
}


def metric_label(name: str, index: int | None = None) -> str:
    """``"RMS z''_m (m/s^2)"``, ``"RMS eta1 FL (dyn/static load)"``.

    Parameters
    ----------
    name : str
        A metric key; ``name[i]`` (1-based, as the tables' flat keys) is understood too.
    index : int or None
        0-based corner of a per-corner metric.
    """
    if index is None and name.endswith("]") and "[" in name:
        base, _, num = name[:-1].partition("[")
        if num.isdigit():
            name, index = base, int(num) - 1
    label, unit = METRIC_LABELS.get(name, (name, ""))
    if index is not None:
        corner = CORNERS[index] if 0 <= index < len(CORNERS) else ""
        label = f"{label}{index + 1} {corner}".rstrip()
    return f"{label} ({unit})" if unit else label
