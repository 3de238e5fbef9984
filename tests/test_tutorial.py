"""docs/tutorial.md is a doctest: every output on that page is what the code prints."""
import doctest
from pathlib import Path

import matplotlib

matplotlib.use("Agg")   # the tutorial's time_response_plot needs no screen


def test_tutorial_runs_as_written():
    path = Path(__file__).resolve().parents[1] / "docs" / "tutorial.md"
    result = doctest.testfile(str(path), module_relative=False,
                              optionflags=doctest.NORMALIZE_WHITESPACE | doctest.ELLIPSIS)
    assert result.attempted >= 25          # the page's examples ran (not skipped)
    assert result.failed == 0, f"{result.failed} tutorial example(s) failed (see output above)"
