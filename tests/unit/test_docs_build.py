"""The docs site builds with no warning (``mkdocs build --strict``), API reference included."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_docs_build_strict_renders_the_api(tmp_path: Path) -> None:
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict",
                           "-f", str(ROOT / "mkdocs.yml"), "-d", str(tmp_path / "site")],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "WARNING" not in proc.stderr, proc.stderr[-3000:]
    api = (tmp_path / "site" / "api" / "controller" / "index.html").read_text()
    # the protocol's methods, from the numpydoc docstrings, with a parameter's SI unit
    for text in ("on_sample", "new_sequence", "on_missing", "rad/s"):
        assert text in api, text
    protocol = (tmp_path / "site" / "api" / "protocol" / "index.html").read_text()
    assert "closed_loop" in protocol and "start_road_test" in protocol  # tables from the DBC
    # Sphinx roles became links or code, never text
    assert ":class:`" not in api and ":func:`" not in protocol
