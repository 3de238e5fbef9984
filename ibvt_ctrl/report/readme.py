"""The README's results table, generated from the reports (issue 26: nothing hand-copied).

The table between ``<!-- results:begin -->`` and ``<!-- results:end -->`` in ``README.md`` is
one row per study of a reports tree: the study, linked to its ``report.md``, and the headline
the study wrote (``timing.json``). ``python -m ibvt_ctrl.report.readme`` rewrites it after a
regeneration; ``tests/test_readme.py`` checks that it matches the committed reports.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

__all__ = ["BEGIN", "END", "results_table", "update_readme", "main"]

BEGIN = "<!-- results:begin -->"
END = "<!-- results:end -->"


def results_table(reports: Path, link_prefix: str = "reports") -> str:
    """The markdown table of the studies in ``reports`` (in the registry's order, then any
    other folder with a ``timing.json``), each linked to its report and with its headline."""
    from . import STUDIES

    reports = Path(reports)
    names = [n for n in STUDIES if (reports / n / "timing.json").exists()]
    names += sorted(p.parent.name for p in reports.glob("*/timing.json")
                    if p.parent.name not in names and p.parent.name != "benchmark")
    lines = ["| study | what it found (its headline) |", "|---|---|"]
    for name in names:
        headline = json.loads((reports / name / "timing.json").read_text()).get("headline", "")
        headline = headline.replace("|", "\\|")
        lines.append(f"| [`{name}`]({link_prefix}/{name}/report.md) | {headline} |")
    return "\n".join(lines)


def update_readme(readme: Path, reports: Path) -> bool:
    """Rewrite the table between the markers; True if the file changed.

    Raises
    ------
    ValueError
        If the markers are missing or out of order.
    """
    readme = Path(readme)
    text = readme.read_text()
    a, b = text.find(BEGIN), text.find(END)
    if a < 0 or b < a:
        raise ValueError(f"{readme}: the markers {BEGIN!r} and {END!r} are missing or out of "
                         f"order")
    new = text[:a + len(BEGIN)] + "\n" + results_table(reports) + "\n" + text[b:]
    if new != text:
        readme.write_text(new)
    return new != text


def main(argv=None) -> int:
    """``python -m ibvt_ctrl.report.readme [README.md] [reports]``."""
    args = list(sys.argv[1:] if argv is None else argv)
    readme = Path(args[0]) if args else Path("README.md")
    reports = Path(args[1]) if len(args) > 1 else Path("reports")
    changed = update_readme(readme, reports)
    print(f"{readme}: results table {'rewritten' if changed else 'already up to date'}")
    return 0


if __name__ == "__main__":   # pragma: no cover
    sys.exit(main())
