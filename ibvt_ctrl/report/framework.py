"""The report framework: studies produce content, this module writes it.

A study is a function ``run(quick: bool) -> StudyOutput``. :func:`write_reports` writes,
for each study, ``<out>/<study>/report.md``, ``metrics.json`` and the PNG figures, and an
``<out>/index.html`` linking them all. Only this module (and the CLI) touches files.
"""
from __future__ import annotations

import html
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

__all__ = ["StudyOutput", "Study", "STUDIES", "register_study", "write_reports"]


@dataclass
class StudyOutput:
    """What a study hands to the report writer.

    Parameters
    ----------
    title : str
    markdown : str
        The body of ``report.md``; figures are referenced as ``![caption](name.png)``.
    metrics : dict
        JSON-serialisable numbers, written to ``metrics.json``.
    figures : dict of str to matplotlib Figure
        File stem -> figure.
    """

    title: str
    markdown: str
    metrics: dict
    figures: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Study:
    name: str
    title: str
    run: Callable[[bool], StudyOutput]


#: Registered studies, in report order.
STUDIES: dict = {}


def register_study(name: str, title: str):
    """Decorator registering ``run(quick) -> StudyOutput`` as study ``name``."""

    def deco(fn):
        STUDIES[name] = Study(name, title, fn)
        return fn

    return deco


def _json_default(obj):
    import numpy as np

    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _write_study(folder: Path, out: StudyOutput, wall: float) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for stem, fig in out.figures.items():
        fig.savefig(folder / f"{stem}.png", dpi=110)
    metrics = dict(out.metrics)
    metrics["study_wall_time_s"] = round(wall, 3)
    (folder / "metrics.json").write_text(
        json.dumps(metrics, indent=2, sort_keys=True, default=_json_default) + "\n")
    (folder / "report.md").write_text(f"# {out.title}\n\n{out.markdown.strip()}\n")


def _index_html(entries) -> str:
    items = "\n".join(
        f'<li><a href="{html.escape(name)}/report.md">{html.escape(title)}</a> '
        f'(<a href="{html.escape(name)}/metrics.json">metrics.json</a>; '
        + ", ".join(f'<a href="{html.escape(name)}/{html.escape(f)}.png">{html.escape(f)}</a>'
                    for f in figs)
        + f") — {wall:.1f} s</li>"
        for name, title, figs, wall in entries)
    thumbs = "\n".join(
        f'<h2>{html.escape(title)}</h2>\n' + "\n".join(
            f'<figure><img src="{html.escape(name)}/{html.escape(f)}.png" width="640">'
            f'<figcaption>{html.escape(f)}</figcaption></figure>' for f in figs)
        for name, title, figs, _ in entries)
    return ("<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>ibvt-ctrl reports"
            "</title></head>\n<body>\n<h1>ibvt-ctrl reports</h1>\n<ul>\n" + items +
            "\n</ul>\n" + thumbs + "\n</body></html>\n")


def write_reports(out_dir, names=None, quick: bool = False, progress=None) -> dict:
    """Run studies and write their reports under ``out_dir``.

    Each study folder is written to a temporary folder first and moved into place, so an
    interrupted run leaves the previous report of that study intact.

    Parameters
    ----------
    out_dir : path
    names : sequence of str, optional
        Studies to run (default: all registered).
    quick : bool
        Fewer and shorter runs.
    progress : callable, optional
        ``progress(message)`` for status lines.

    Returns
    -------
    dict
        study name -> wall time [s].
    """
    out_dir = Path(out_dir)
    names = list(STUDIES) if not names else list(names)
    unknown = [n for n in names if n not in STUDIES]
    if unknown:
        raise ValueError(f"unknown study {unknown[0]!r}; available: {sorted(STUDIES)}")
    out_dir.mkdir(parents=True, exist_ok=True)
    walls = {}
    for name in names:
        study = STUDIES[name]
        if progress:
            progress(f"study {name}: running{' (quick)' if quick else ''} ...")
        start = time.perf_counter()
        out = study.run(quick)
        wall = time.perf_counter() - start
        tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=out_dir))
        try:
            _write_study(tmp, out, wall)
            final = out_dir / name
            old = None
            if final.exists():
                old = out_dir / f".{name}-old-{os.getpid()}"
                final.rename(old)
            tmp.rename(final)
            if old is not None:
                shutil.rmtree(old)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp)
        walls[name] = wall
        if progress:
            progress(f"study {name}: done in {wall:.1f} s -> {out_dir / name}")
    entries = []
    for name in STUDIES:
        folder = out_dir / name
        if folder.is_dir():
            figs = sorted(p.stem for p in folder.glob("*.png"))
            try:
                wall = json.loads((folder / "metrics.json").read_text()).get("study_wall_time_s", 0.0)
            except (OSError, ValueError):
                wall = 0.0
            entries.append((name, STUDIES[name].title, figs, wall))
    (out_dir / "index.html").write_text(_index_html(entries))
    return walls
