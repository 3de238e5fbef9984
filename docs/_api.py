"""docs/api.md, the API reference page: every public module of ``ibvt_ctrl`` (one with an
``__all__``) and its names, by autodoc. ``python docs/_api.py`` rewrites it;
``tests/test_docs.py`` checks that it is current."""
from __future__ import annotations

import importlib
import pkgutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def public_modules() -> list:
    """The modules of ``ibvt_ctrl`` with an ``__all__`` (not packages, not private)."""
    import ibvt_ctrl

    out = []
    for info in pkgutil.walk_packages(ibvt_ctrl.__path__, "ibvt_ctrl."):
        if "._" in info.name:
            continue
        mod = importlib.import_module(info.name)
        if getattr(mod, "__all__", None) and not hasattr(mod, "__path__"):
            out.append(info.name)
    return sorted(out)


def api_markdown() -> str:
    lines = ["# API reference", "",
             "Every public module of `ibvt_ctrl` (one with an `__all__`) and each name of its",
             "`__all__`, from the numpydoc docstrings. The top-level `ibvt_ctrl` re-exports the",
             "main ones (`ib.simulate`, `ib.make_controller`, `ib.tune`, ...).", ""]
    for name in public_modules():
        lines += [f"## `{name}`", "", "```{eval-rst}", f".. automodule:: {name}",
                  "   :members:", "```", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.path.insert(0, str(HERE.parent))
    (HERE / "api.md").write_text(api_markdown())
    print(f"wrote {HERE / 'api.md'}")
