"""The documentation (issue 26): the API page covers every public module, and every file,
module and name a ``docs/*.md`` page cites exists."""
from __future__ import annotations

import importlib
import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted(p for p in DOCS.glob("*.md") if p.name != "api.md")


def _api_module():
    spec = importlib.util.spec_from_file_location("docs_api", DOCS / "_api.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_api_page_is_current():
    assert (DOCS / "api.md").read_text() == _api_module().api_markdown(), (
        "docs/api.md is out of date: run python docs/_api.py")


def test_every_public_name_is_in_a_documented_module():
    api = _api_module()
    for name in api.public_modules():
        mod = importlib.import_module(name)
        for attr in mod.__all__:
            assert hasattr(mod, attr), f"{name}.__all__ names {attr!r}, which it lacks"


_PATH = re.compile(r"`((?:ibvt_ctrl|docs|analysis|benchmarks|tests|examples|reports|\.ci|"
                   r"sim|laws|model|blocks|report|plotting|vision)/[\w./*-]+)`")
_NAME = re.compile(r"`(ibvt_ctrl(?:\.\w+)+)`")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_cited_paths_and_names_exist(page):
    text = page.read_text()
    missing = []
    for path in set(_PATH.findall(text)):
        path = path.rstrip(".")
        # (a page cites a file from the repository root or from the package's folder)
        bases = (ROOT, ROOT / "ibvt_ctrl")
        if "*" in path:
            found = any(list(b.glob(path)) for b in bases)
        else:
            found = any((b / path).exists() for b in bases)
        head, _, tail = path.rpartition("/")
        stem, dot, attr = tail.partition(".")
        if not found and dot and attr not in ("py", "md", "toml", "json", "png", "ipynb"):
            # ``laws/step.controller_step``: a module of the package and a name in it
            module = "ibvt_ctrl." + (head + "/" + stem).replace("/", ".").removeprefix(
                "ibvt_ctrl.")
            try:
                found = hasattr(importlib.import_module(module), attr.split(".")[0])
            except ImportError:
                found = False
        if not found:
            missing.append(path)
    for dotted in set(_NAME.findall(text)):
        parts = dotted.split(".")
        for k in range(len(parts), 0, -1):        # the longest importable prefix
            try:
                obj = importlib.import_module(".".join(parts[:k]))
            except ImportError:
                continue
            for attr in parts[k:]:
                obj = getattr(obj, attr, None)
            if obj is None:
                missing.append(dotted)
            break
        else:
            missing.append(dotted)
    assert not missing, f"{page.name} cites what does not exist: {sorted(missing)}"
