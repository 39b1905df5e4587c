"""The integrity of a ``bench run``: is each result the controller's, or does it say it is not.

The plant node keeps one record per road test and per campaign (:mod:`sim.integrity`); its stats
file (``plant.json``) carries them: each road test's inside its result, all of them in
``integrity``. This module puts them into the summary (``roads.<road>.<mode>.integrity``,
``campaign.integrity``, ``valid``) and renders the table printed next to Table 2.
"""

from __future__ import annotations

from typing import Any

from sim.integrity import integrity_valid, invalid_reasons

#: ``bench run``'s exit code when a road test or the campaign is not valid (``--allow-invalid``:
#: 0); 1 is a failed run, 2 a bad input, 130 an interrupt.
EXIT_INVALID = 3

COLUMNS = (("valid", "valid"), ("ticks", "ticks"), ("deadline_misses", "misses"),
           ("overruns", "overruns"), ("late_answers", "late"), ("missing_answers", "missing"),
           ("fallbacks", "fallbacks"), ("auth_rejected", "forged"),
           ("second_talker", "2nd talker"), ("max_start_jitter_us", "max jitter us"),
           ("rejected_frames", "rejected"), ("suspect_frames", "suspect"))


def _checked(record: Any) -> dict[str, Any] | None:
    if not isinstance(record, dict):
        return None
    return {**record, "valid": integrity_valid(record), "why": invalid_reasons(record)}


def campaign_integrity(plant: dict[str, Any]) -> dict[str, Any] | None:
    """The last campaign record of the plant's stats (None: no campaign ran)."""
    records = [r for r in plant.get("integrity", []) if isinstance(r, dict)
               and r.get("mode") == "campaign"]
    return _checked(records[-1]) if records else None


def test_records(plant: dict[str, Any], test_ids: list[int | None]) -> list[dict[str, Any] | None]:
    """The integrity record of each road test in ``test_ids`` (the rig's ``TestId``s), from the
    plant's stats ``plant``; None where the plant has no result of that test."""
    by_id = {r.get("test_id"): r for r in plant.get("results", []) if isinstance(r, dict)}
    return [None if t is None or t not in by_id else _checked(by_id[t].get("integrity"))
            for t in test_ids]


def road_entry(result: dict[str, Any]) -> dict[str, Any]:
    """A road test's summary entry: its metrics plus its ``integrity`` record."""
    return {**result["metrics"], "integrity": _checked(result.get("integrity"))}


def records(summary: dict[str, Any]) -> list[tuple[str, dict[str, Any] | None]]:
    """``(label, record)`` of the campaign (when one ran) and of every road test, in order."""
    out: list[tuple[str, dict[str, Any] | None]] = []
    camp = summary.get("campaign") or {}
    if camp.get("ran"):
        out.append(("campaign", camp.get("integrity")))
    for road, modes in summary.get("roads", {}).items():
        for mode in ("passive", "active"):
            if mode in modes:
                out.append((f"{road} {mode}", modes[mode].get("integrity")))
    return out


def run_valid(summary: dict[str, Any]) -> bool:
    """Every record present and valid (a missing record is not valid)."""
    return all(rec is not None and rec["valid"] for _, rec in records(summary))


def mode_valid(summary: dict[str, Any], road: str, mode: str) -> bool | None:
    """Validity of one road test (None: no such test)."""
    entry = summary.get("roads", {}).get(road, {}).get(mode)
    if entry is None:
        return None
    rec = entry.get("integrity")
    return rec is not None and bool(rec["valid"])


def integrity_rows(summary: dict[str, Any]) -> list[list[str]]:
    """Rows ``test, valid, ticks, misses, ..., why`` (labels of :data:`COLUMNS`)."""
    rows = []
    for label, rec in records(summary):
        if rec is None:
            rows.append([label, "INVALID (no record)"] + ["-"] * len(COLUMNS))
            continue
        row = [label]
        for key, _ in COLUMNS:
            v = rec.get(key)
            row.append(("yes" if v else "INVALID") if key == "valid"
                       else "-" if v is None else f"{v:g}" if isinstance(v, float) else str(v))
        row.append("; ".join(invalid_reasons(rec)) or "-")
        rows.append(row)
    return rows


def integrity_header() -> list[str]:
    return ["test", *(label for _, label in COLUMNS), "why"]


#: Columns a terminal always shows; the others only when a row has something in them.
CORE = ("test", "valid", "ticks", "misses", "fallbacks", "why")


def integrity_table(summary: dict[str, Any], compact: bool = False
                    ) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the integrity table; ``compact`` (a terminal) leaves out the columns
    other than :data:`CORE` that are 0 or empty in every row."""
    head, rows = integrity_header(), integrity_rows(summary)
    if not compact:
        return head, rows
    keep = [i for i, name in enumerate(head)
            if name in CORE or any(r[i] not in ("0", "-") for r in rows)]
    return [head[i] for i in keep], [[r[i] for i in keep] for r in rows]


def final_exit_code(summary: dict[str, Any], rc: int, allow_invalid: bool) -> int:
    """``bench run``'s exit code: ``rc`` when the run failed, else :data:`EXIT_INVALID` for a
    result that is not valid (0 with ``allow_invalid``), else 0."""
    if rc != 0 or summary.get("valid", run_valid(summary)) or allow_invalid:
        return rc
    return EXIT_INVALID
