"""Shared settings and bookkeeping of the fuzz harnesses.

``make test`` runs a small fixed slice (derandomized, :data:`DEFAULT_EXAMPLES` per harness).
``tests/fuzz/run_fuzz.py`` sets ``SUSPENSION_BENCH_FUZZ_EXAMPLES`` (per harness) and
``SUSPENSION_BENCH_FUZZ_REPORT`` (a JSON file) for the long campaign.
"""

from __future__ import annotations

import os
from collections import Counter

from hypothesis import HealthCheck, settings

DEFAULT_EXAMPLES = 40
EXAMPLES = int(os.environ.get("SUSPENSION_BENCH_FUZZ_EXAMPLES", DEFAULT_EXAMPLES))
LONG = "SUSPENSION_BENCH_FUZZ_EXAMPLES" in os.environ

#: Hypothesis settings of every harness: fixed seed in ``make test``, random in the campaign.
FUZZ = settings(
    max_examples=EXAMPLES,
    derandomize=not LONG,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                           HealthCheck.filter_too_much, HealthCheck.data_too_large],
)

#: inputs run per harness
INPUTS: Counter[str] = Counter()
#: exceptions that escaped, per harness: "Type: first line" -> count
ESCAPED: dict[str, Counter[str]] = {}
#: one example input (hex, first 200 bytes) per escaped exception kind
EXAMPLE: dict[str, str] = {}


def note_input(harness: str) -> None:
    INPUTS[harness] += 1


def note_escape(harness: str, exc: BaseException, data: bytes = b"") -> None:
    text = str(exc).splitlines()[0][:80] if str(exc) else ""
    kind = f"{type(exc).__module__}.{type(exc).__name__}"
    ESCAPED.setdefault(harness, Counter())[kind] += 1
    EXAMPLE.setdefault(f"{harness}: {kind}", f"{text} | input {data[:200].hex()}")
