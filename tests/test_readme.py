"""The README as the front door (issue 26): short, its results table generated from the
committed reports (not copied by hand), and every file it cites present."""
from __future__ import annotations

import re
from pathlib import Path

from ibvt_ctrl.report.readme import BEGIN, END, results_table

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def test_readme_is_short_and_keeps_the_quickstart_markers():
    text = README.read_text()
    assert len(text.splitlines()) <= 150
    for marker in ("<!-- quickstart-main -->", "<!-- quickstart-tests -->"):
        assert text.count(marker) == 1, marker
    assert "ibvt-ctrl report" in text and 'pip install ".[test]"' in text


def test_results_table_is_the_reports_headlines():
    text = README.read_text()
    table = text[text.index(BEGIN) + len(BEGIN):text.index(END)].strip()
    assert table == results_table(ROOT / "reports"), (
        "README's results table differs from the reports: run python -m ibvt_ctrl.report.readme")
    assert table.count("\n") >= 10          # a row per study


def test_every_file_the_readme_cites_exists():
    text = README.read_text()
    cited = set(re.findall(r"\]\(((?:docs|reports|analysis|examples)/[^)#\s]+)\)", text))
    cited |= set(re.findall(r"`((?:docs|analysis|examples)/[\w./-]+\.(?:md|toml|ipynb))`", text))
    assert cited
    missing = sorted(p for p in cited if not (ROOT / p).exists())
    assert not missing, missing
