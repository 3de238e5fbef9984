"""docs/tutorial.md is a MyST-NB notebook that the documentation site executes; this test runs
its code cells in order, in one namespace, as the kernel would. Its ``assert`` lines are the
page's expected results, so a changed result, or a cell that raises, fails here."""
from __future__ import annotations

import ast
import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")   # the tutorial's time_response_plot needs no screen
import matplotlib.pyplot as plt  # noqa: E402

PAGE = Path(__file__).resolve().parents[1] / "docs" / "tutorial.md"
_FENCE = re.compile(r"^(`{3,})\s*(\{[\w-]+\}|[\w-]+)?")
_PYTHON = {"python", "py", "python3", "pycon", "ipython", "ipython3"}


def _code_cells(text: str) -> list[tuple[int, str]]:
    """The ``{code-cell}`` blocks of a MyST notebook, as (first line number, source)."""
    lines = text.splitlines()
    cells, i = [], 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, kind = m.group(1), m.group(2)
        assert kind not in _PYTHON, (
            f"tutorial.md:{i + 1}: a ```{kind} block is not executed by the site; "
            "write it as a ```{code-cell} ipython3 cell")
        j = i + 1
        if kind != "{code-cell}":                 # another block (bash, a directive): skip
            i = lines.index(fence, j) + 1
            continue
        if j < len(lines) and lines[j].strip() == "---":        # YAML cell options
            j = lines.index("---", j + 1) + 1
        while j < len(lines) and lines[j].startswith(":"):     # short-form cell options
            j += 1
        end = lines.index(fence, j)
        cells.append((j + 1, "\n".join(lines[j:end])))
        i = end + 1
    return cells


def test_tutorial_page_is_a_mystnb_notebook():
    text = PAGE.read_text()
    head = text.split("---\n", 2)
    assert text.startswith("---\n") and "file_format: mystnb" in head[1], (
        "docs/tutorial.md lost its MyST-NB header: the site would show it unexecuted")
    assert "name: python3" in head[1]
    assert ">>>" not in text, "doctest prompts on a notebook page are never run"


def test_tutorial_runs_as_written():
    cells = _code_cells(PAGE.read_text())
    assert len(cells) >= 8
    checks = 0
    for _, src in cells:
        assert not re.search(r"^\s*[%!]", src, re.M), "IPython magics do not run in this test"
        checks += sum(isinstance(node, ast.Assert) for node in ast.walk(ast.parse(src)))
    assert checks >= 25, f"the tutorial checks {checks} results; the doctest checked 25"

    namespace: dict = {"__name__": "__tutorial__"}
    ran = 0
    try:
        for line, src in cells:
            # padded so that a traceback names the line of docs/tutorial.md
            exec(compile("\n" * (line - 1) + src, str(PAGE), "exec"), namespace)
            ran += 1
    finally:
        plt.close("all")
    assert ran == len(cells)
