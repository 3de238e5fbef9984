"""The report framework: studies produce content, this module writes it.

A study is a function ``run(quick: bool) -> StudyOutput`` (optionally taking the keywords
``progress``, a ``progress(done, total)`` that it calls as its work advances, and
``slow_demos``, true when the slow demonstrations it leaves out by default are wanted). :func:`write_reports`
writes, for each study, ``<out>/<study>/report.md``, ``metrics.json`` (deterministic: the
same seeds give the same file), ``timing.json`` (wall and CPU times, the figures' write times) and the figures as PNG and SVG,
and ``<out>/index.html``: one self-contained page with every study's text, tables and
figures (images inlined). Every file is written to a temporary folder first and moved into
place, so an interrupted run leaves the previous report intact. Only this module (and the
CLI) touches files.
"""
from __future__ import annotations

import base64
import html
import inspect
import json
import os
import re
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import markdown as _markdown
from matplotlib.animation import PillowWriter

from .progress import eta_text

__all__ = ["StudyOutput", "Study", "STUDIES", "register_study", "write_reports", "split_timing",
           "worker_threads",
           "TIMING_KEYS", "SVG_HASH_SALT", "save_figure", "save_gif", "previous_wall_time",
           "runs_in_worker", "schedule", "loops_cached", "wait_for_compiled_loops",
           "REFERENCE_REPORTS", "project_folder",
           "order_times"]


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
    timing : dict
        Wall times and other numbers that change from run to run (``timing.json``), kept
        out of ``metrics.json`` so that the same seeds give the same metrics file.
    headline : str
        One line for the summary table at the end of ``ibvt-ctrl report``.
    animations : dict of str to matplotlib FuncAnimation or list of RGB frames
        File stem -> animation, written as an animated GIF (:func:`save_gif`).
    """

    title: str
    markdown: str
    metrics: dict
    figures: dict = field(default_factory=dict)
    timing: dict = field(default_factory=dict)
    headline: str = ""
    animations: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Study:
    """A registered study. ``compiled_start`` False: its first part runs no compiled
    simulation loop (python-control runs, linear analysis), so a parallel report starts
    it while another worker compiles the loops (:func:`schedule`)."""

    name: str
    title: str
    run: Callable[[bool], StudyOutput]
    compiled_start: bool = True


#: Registered studies, in report order.
STUDIES: dict = {}


def register_study(name: str, title: str, *, compiled_start: bool = True):
    """Decorator registering ``run(quick) -> StudyOutput`` as study ``name``
    (``compiled_start``: see :class:`Study`)."""

    def deco(fn):
        STUDIES[name] = Study(name, title, fn, compiled_start)
        return fn

    return deco


def _json_default(obj):
    import numpy as np

    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


#: Frame rate [1/s] and resolution [dpi] of the animated GIFs.
GIF_FPS, GIF_DPI = 10, 60

#: Keys that hold wall-clock times: never written to metrics.json (see :func:`split_timing`).
TIMING_KEYS = ("wall_time_s",)


def split_timing(obj):
    """``obj`` without its :data:`TIMING_KEYS` entries, and the number of entries removed.
    metrics.json must not change between runs with the same seeds; wall times do."""
    if isinstance(obj, dict):
        kept, n = {}, 0
        for k, v in obj.items():
            if k in TIMING_KEYS:
                n += 1
                continue
            kept[k], m = split_timing(v)
            n += m
        return kept, n
    if isinstance(obj, (list, tuple)):
        parts = [split_timing(v) for v in obj]
        return [p for p, _ in parts], sum(m for _, m in parts)
    return obj, 0


#: Salt of matplotlib's SVG element ids: fixed, so that a figure is written byte for byte
#: the same on every run (matplotlib salts them randomly unless ``svg.hashsalt`` is set).
SVG_HASH_SALT = "ibvt-ctrl"


def save_figure(fig, path: Path, **kwargs) -> None:
    """``fig.savefig(path)`` so that the same figure gives the same bytes on every run: no
    creation date in the metadata (SVG's ``dc:date``, PNG's none by default) and a fixed SVG
    id salt (:data:`SVG_HASH_SALT`)."""
    import matplotlib

    path = Path(path)
    meta = {"Date": None} if path.suffix in (".svg", ".pdf") else {}
    with matplotlib.rc_context({"svg.hashsalt": SVG_HASH_SALT}):
        fig.savefig(path, metadata=meta, **kwargs)


def save_gif(anim, path: Path, fps: int | None = None, dpi: int | None = None) -> None:
    """Write an animation as an animated GIF (``fps`` and ``dpi`` default to
    :data:`GIF_FPS` and :data:`GIF_DPI`).

    An animation of :mod:`ibvt_ctrl.plotting.animation` (it carries ``frame_update``, which
    returns the artists it changes, as FuncAnimation's blitting asks) is drawn by blitting:
    the figure without those artists once on an Agg canvas, then per frame that background
    and the changed artists, handed to Pillow. matplotlib's ``PillowWriter`` redraws the
    whole figure twice per frame through ``savefig``: 0.2 s against 5-7 s for 80 frames
    (a full redraw per frame took 2.6 s; measured 2026-12-16, the frames differ in a few
    anti-aliased pixels where a moving trace crosses the legend). Any other
    ``FuncAnimation`` is saved with ``PillowWriter``; a list of RGB frames (``(H, W, 3)``
    uint8 arrays, e.g. MuJoCo's renders) is handed to Pillow as it is.
    """
    fps = GIF_FPS if fps is None else fps
    dpi = GIF_DPI if dpi is None else dpi
    if isinstance(anim, (list, tuple)):
        from PIL import Image

        images = [Image.fromarray(f) for f in anim]
        images[0].save(path, save_all=True, append_images=images[1:],
                       duration=int(1000 / fps), loop=0)
        return
    update = getattr(anim, "frame_update", None)
    if update is None:
        anim.save(path, writer=PillowWriter(fps=fps), dpi=dpi)
        return
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    fig = anim.figure
    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    moving = list(update(0))
    for artist in moving:
        artist.set_animated(True)
    try:
        canvas.draw()                              # the background: all but the moving
        background = canvas.copy_from_bbox(fig.bbox)
        frames = []
        for k in range(anim.frame_count):
            canvas.restore_region(background)
            for artist in update(k):
                fig.draw_artist(artist)
            frames.append(Image.frombuffer("RGBA", canvas.get_width_height(),
                                           canvas.buffer_rgba(), "raw", "RGBA", 0, 1).copy())
    finally:
        for artist in moving:
            artist.set_animated(False)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps),
                   loop=0)


def _write_study(folder: Path, out: StudyOutput, wall: float, quick: bool = False,
                 cpu: float | None = None) -> None:
    svg = not quick   # quick: draft PNGs only
    folder.mkdir(parents=True, exist_ok=True)
    written = {}      # wall time [s] of each figure's and animation's files
    for stem, fig in out.figures.items():
        start = time.perf_counter()
        save_figure(fig, folder / f"{stem}.png", dpi=110 if svg else 72)   # quick: drafts
        if svg:
            save_figure(fig, folder / f"{stem}.svg")
        written[stem] = round(time.perf_counter() - start, 3)
    for stem, anim in out.animations.items():
        start = time.perf_counter()
        save_gif(anim, folder / f"{stem}.gif")
        written[stem] = round(time.perf_counter() - start, 3)
    metrics, _ = split_timing(out.metrics)
    (folder / "metrics.json").write_text(
        json.dumps(metrics, indent=2, sort_keys=True, default=_json_default) + "\n")
    timing = dict(out.timing)
    timing["study_wall_time_s"] = round(wall, 3)
    if cpu is not None:
        timing["study_cpu_time_s"] = round(cpu, 3)
    timing["figures_wall_time_s"] = written
    timing["quick"] = bool(quick)
    timing["headline"] = out.headline
    (folder / "timing.json").write_text(
        json.dumps(timing, indent=2, sort_keys=True, default=_json_default) + "\n")
    (folder / "report.md").write_text(f"# {out.title}\n\n{out.markdown.strip()}\n")


_IMG_TAG = re.compile(r'<img alt="([^"]*)" src="([^"/]+\.(png|gif))"\s*/?>')


def _study_html(folder: Path) -> str:
    """A study's report.md as HTML with its PNG figures inlined (data URIs)."""
    text = (folder / "report.md").read_text()
    body = _markdown.markdown(text, extensions=["tables", "fenced_code"])

    def inline(m):
        path = folder / m.group(2)
        if not path.is_file():
            return m.group(0)
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        return (f'<figure><img alt="{m.group(1)}" src="data:image/{m.group(3)};base64,{data}">'
                f'<figcaption>{m.group(1)}</figcaption></figure>')

    return _IMG_TAG.sub(inline, body)


_CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;
line-height:1.45;color:#222}table{border-collapse:collapse;font-size:.85em;margin:1em 0}
td,th{border:1px solid #ccc;padding:.25em .5em}th{background:#f3f3f3}
img{max-width:100%;height:auto}figure{margin:1em 0}figcaption{color:#666;font-size:.85em}
nav li{margin:.2em 0}section{border-top:2px solid #ddd;margin-top:2em}code{background:#f6f6f6}"""


#: On load the page records how many of its images decoded (body data-images-loaded="k/n"),
#: so a headless browser can check it (.ci/check-report-page).
_SELF_CHECK = ("<script>window.addEventListener('load',function(){var im=document.images,k=0;"
               "for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0){k++;}}"
               "document.body.setAttribute('data-images-loaded',k+'/'+im.length);});</script>")


def _index_html(out_dir: Path, entries) -> str:
    rows = "\n".join(
        f'<tr><td><a href="#{html.escape(name)}">{html.escape(title)}</a></td>'
        f'<td>{html.escape(headline)}</td><td>{wall:.1f}</td>'
        f'<td><a href="{html.escape(name)}/report.md">report.md</a> · '
        f'<a href="{html.escape(name)}/metrics.json">metrics.json</a></td></tr>'
        for name, title, headline, wall in entries)
    sections = "\n".join(
        f'<section id="{html.escape(name)}">\n{_study_html(out_dir / name)}\n</section>'
        for name, _, _, _ in entries)
    return ("<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<title>ibvt-ctrl reports</title><style>" + _CSS + "</style></head>\n<body>\n"
            "<h1>ibvt-ctrl reports</h1>\n<table><tr><th>study</th><th>headline</th>"
            "<th>wall [s]</th><th>files</th></tr>\n" + rows + "\n</table>\n" + sections +
            "\n" + _SELF_CHECK + "\n</body></html>\n")


def _replace_dir(tmp: Path, final: Path) -> None:
    old = None
    if final.exists():
        old = final.parent / f".{final.name}-old-{os.getpid()}"
        final.rename(old)
    tmp.rename(final)
    if old is not None:
        shutil.rmtree(old)


def previous_wall_time(out_dir: Path, name: str, quick: bool) -> float | None:
    """Wall time [s] of study ``name`` in the report already under ``out_dir``, if that
    report was made in the same mode (quick or full), else None: the basis of the
    estimate of what is left."""
    try:
        timing = json.loads((Path(out_dir) / name / "timing.json").read_text())
    except (OSError, ValueError):
        return None
    if bool(timing.get("quick", False)) != bool(quick):
        return None
    wall = timing.get("study_wall_time_s")
    return float(wall) if isinstance(wall, (int, float)) else None


def _is_project_root(root: Path) -> bool:
    """``root`` is a checkout of this project: its ``pyproject.toml`` names ``ibvt-ctrl``."""
    try:
        text = (root / "pyproject.toml").read_text()
    except OSError:
        return False
    return 'name = "ibvt-ctrl"' in text


def project_folder(name: str) -> Path:
    """The repository's folder ``name`` (``reports``, ``analysis/tuned``): in the working
    directory when it is a checkout of this project (the README's commands run from the
    clone, and ``pip install .`` puts the package in site-packages, away from it), else
    beside the package's source tree when that is one (an editable install); else the
    working directory's path."""
    for root in (Path.cwd(), Path(__file__).resolve().parents[2]):
        if _is_project_root(root):
            return root / name
    return Path.cwd() / name


#: The committed reports (the repository's ``reports`` folder, :func:`project_folder`):
#: their study times order the studies of a report written into a folder that holds no
#: report yet (:func:`order_times`).
REFERENCE_REPORTS = project_folder("reports")


def order_times(out_dir: Path, names, quick: bool) -> dict:
    """The times [s] :func:`schedule` orders studies ``names`` by: each one's wall time in
    the report already under ``out_dir`` (:func:`previous_wall_time`), else in the
    committed full report (:data:`REFERENCE_REPORTS`; for a quick report too, where only
    the order counts), else None. Without them a report into a new folder ran the studies
    in the order they are listed: robust-eso, the longest, started after four others and
    paper after six (measured 2026-12-18)."""
    out = {}
    for n in names:
        t = previous_wall_time(out_dir, n, quick)
        out[n] = t if t is not None else previous_wall_time(REFERENCE_REPORTS, n, False)
    return out


def _expectation(expected: dict, remaining: list, workers: int = 1) -> str:
    """`` (last run 71.7 s; about 2 min 30 s left in all)`` for the study about to run
    (the first of ``remaining``), from the previous report's times (their sum, shared by
    ``workers`` processes); empty when unknown."""
    last = expected.get(remaining[0])
    if last is None:
        return ""
    known = [expected[n] for n in remaining if expected.get(n) is not None]
    unknown = len(remaining) - len(known)
    left = eta_text(sum(known) / workers) + (f" (+{unknown} not timed before)" if unknown
                                             else "")
    return f" (last run {last:.1f} s; {left} in all)"


def _run_study(study: Study, quick: bool, progress, slow_demos: bool = False):
    params = inspect.signature(study.run).parameters
    kwargs = {}
    if progress is not None and "progress" in params:
        kwargs["progress"] = progress
    if "slow_demos" in params:
        kwargs["slow_demos"] = slow_demos
    return study.run(quick, **kwargs)


def _cpu_time() -> float:
    """CPU time [s] of this process (all its threads) and of its children that ended
    (a study's process pool): on a machine shared with other work a study's wall time
    says how busy the machine was, its CPU time what the study cost."""
    import resource

    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + kids.ru_utime + kids.ru_stime


def _run_and_write(study: Study, out_dir: Path, quick: bool, slow_demos: bool,
                   progress) -> dict:
    """Run one study and write its folder (aside, then moved into place)."""
    start, cpu = time.perf_counter(), _cpu_time()
    out = _run_study(study, quick, progress, slow_demos)
    wall = time.perf_counter() - start
    cpu = _cpu_time() - cpu
    tmp = Path(tempfile.mkdtemp(prefix=f".{study.name}-", dir=out_dir))
    try:
        tmp.chmod(0o755)   # mkdtemp makes it private; a report is for reading
        _write_study(tmp, out, wall, quick=quick, cpu=cpu)
        _replace_dir(tmp, out_dir / study.name)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return {"wall_time_s": wall, "headline": out.headline}


def runs_in_worker(study: Study) -> bool:
    """Whether ``study`` can run in a worker process: its ``run`` is a module-level
    function of :mod:`ibvt_ctrl.report` (a worker finds it by importing the package); a
    study registered at run time (a TOML study file, a test's) runs in this process."""
    fn = study.run
    return (getattr(fn, "__module__", "").startswith(__name__.rsplit(".", 1)[0] + ".")
            and getattr(fn, "__qualname__", "") == getattr(fn, "__name__", None))


_WORKER_QUEUE = None


def worker_threads(jobs: int, cores: int | None = None) -> int:
    """numba's threads in each of a parallel report's ``jobs`` worker processes: the
    machine's cores shared between them (at least one). Two workers of two threads each on
    two cores made the report 27 % slower: 128.1 s against 101.1 s for the same warm report
    with one thread each (2026-12-24, ``docs/performance.md``)."""
    cores = cores if cores is not None else (os.cpu_count() or 1)
    return max(1, int(cores) // max(1, int(jobs)))


def _init_worker(queue, loops_ready=None, threads=None) -> None:
    """A report worker's start: the message queue, the compiled-loops event, and numba's
    threads (:func:`worker_threads`; set before numba is imported, so the worker's own
    process pools inherit it too; a ``NUMBA_NUM_THREADS`` the user set wins)."""
    global _WORKER_QUEUE, _LOOPS_READY
    _WORKER_QUEUE = queue
    _LOOPS_READY = loops_ready
    if threads is not None and "NUMBA_NUM_THREADS" not in os.environ:
        os.environ["NUMBA_NUM_THREADS"] = str(int(threads))


#: Set by the warm-up job when the simulation loops are compiled (or loaded): a worker
#: holds a study that needs them until then (``Study.compiled_start``), instead of
#: compiling them a second time in parallel (a cold report's paper study can end before
#: the compile does: measured 2026-12-16, the next study compiled again, 83 s instead of
#: 54 s).
_LOOPS_READY = None


def wait_for_compiled_loops() -> None:
    """In a report worker, wait until the warm-up job has compiled (or loaded) the
    simulation loops: for a study registered with ``compiled_start=False`` before its
    first compiled simulation. Returns at once outside a parallel report."""
    if _LOOPS_READY is not None:
        _LOOPS_READY.wait()


def _worker_job(name: str, out_dir: str, quick: bool, slow_demos: bool) -> dict:
    """A worker process's job: run study ``name`` and write its folder; messages
    ``("start"|"progress"|"done", name, ...)`` go to the parent through the queue."""
    import importlib

    importlib.import_module(__name__.rsplit(".", 1)[0])   # registers the studies
    queue = _WORKER_QUEUE
    if STUDIES[name].compiled_start and _LOOPS_READY is not None:
        _LOOPS_READY.wait()
    queue.put(("start", name, None, None))
    res = _run_and_write(STUDIES[name], Path(out_dir), quick, slow_demos,
                         lambda d, t: queue.put(("progress", name, d, t)))
    queue.put(("done", name, res["wall_time_s"], res["headline"]))
    return res


def _warm_up_job() -> float:
    """A worker's first job: compile the simulation loops, or load them from numba's disk
    cache (the sampled loop, then the parallel batch loop), so that the studies that need
    them find them compiled, and sets ``_LOOPS_READY`` for the workers holding such studies;
    seconds taken (0 without numba)."""
    from ..kernels import numba_available

    start = time.perf_counter()
    try:
        if numba_available():
            from ..scenario import paper_scenario
            from ..sim.engines import simulate
            from ..sim.sweep import warm_up

            simulate(paper_scenario(t_final=0.02), "adaptive-eso")
            warm_up(threads=None)
    finally:        # set even on a failure, which the parent reports: no worker waits on
        if _LOOPS_READY is not None:
            _LOOPS_READY.set()
    return time.perf_counter() - start


def schedule(names, expected: dict, jobs: int, cold: bool = False) -> list:
    """The order the worker processes take the studies in, longest first (by the
    ``expected`` times; unknown ones first of all), except for the studies registered with
    ``compiled_start=False`` (their first part needs no compiled loop: python-control runs,
    linear analysis). One worker compiles the simulation loops first
    (:func:`_warm_up_job`); meanwhile the others run such studies instead of compiling the
    loops a second time. With numba's cache warm (the loops load in 0.5 s) the first
    ``jobs - 1`` places go to the longest of them; with ``cold`` (:func:`loops_cached` is
    False: the compile took 28.8–35 s on the AMD EPYC machine, 2026-12-24, longer than the
    paper study's 16 s) all of them go first, so that no worker waits for the compile.
    All of them first in a warm report too started robust-eso, the longest study, 15 s
    later, behind margins (2026-12-24)."""
    def longest_first(ns):
        return sorted(ns, key=lambda n: -(expected.get(n) if expected.get(n) is not None
                                          else float("inf")))

    early = longest_first([n for n in names if not STUDIES[n].compiled_start])
    if not cold:
        early = early[:jobs - 1]
    return early + longest_first([n for n in names if n not in early])


def loops_cached() -> bool:
    """Whether numba's disk cache holds the loops the warm-up job prepares, the sampled loop
    and the parallel batch loop, for this machine (it then loads them in about half a second
    instead of compiling them): :func:`~ibvt_ctrl.kernels.disk_cached`."""
    from ..kernels import disk_cached
    from ..sim.loop import batch_loop, sampled_loop

    return disk_cached(sampled_loop) and disk_cached(batch_loop, parallel=True)


def _run_parallel(names, out_dir: Path, quick: bool, slow_demos: bool, jobs: int,
                  times: dict, announce, finish, study_progress, note) -> dict:
    """Run studies ``names`` in ``jobs`` spawned worker processes in the order of
    :func:`schedule` (by ``times``, :func:`order_times`), after a first job that compiles
    the simulation loops, relaying their progress to this process's callbacks."""
    import multiprocessing as mp
    import queue as _queue
    from concurrent.futures import ProcessPoolExecutor

    order = schedule(names, times, jobs, cold=not loops_cached())
    ctx = mp.get_context("spawn")     # no fork of a process that may hold numba threads
    messages = ctx.Queue()
    loops_ready = ctx.Event()       # set by the warm-up job (_LOOPS_READY)
    results, bars, left = {}, {}, set(order)
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker,
                             initargs=(messages, loops_ready, worker_threads(jobs))) as pool:
        note("compiling the simulation loops in a worker, or loading them from numba's cache "
             "(a first run after installing compiles them, about 20 s) ...")
        warm = pool.submit(_warm_up_job)
        futures = [warm] + [pool.submit(_worker_job, n, str(out_dir), quick, slow_demos)
                            for n in order]
        try:
            while left:
                if warm is not None and warm.done() and warm.exception() is None:
                    note(f"simulation loops ready in {warm.result():.1f} s")
                    warm = None
                try:
                    kind, name, a, b = messages.get(timeout=0.5)
                except _queue.Empty:
                    for f in futures:   # a worker that raised (or died) sends no "done"
                        if f.done() and f.exception() is not None:
                            raise f.exception() from None
                    continue
                if kind == "start":
                    announce(name, [name] + [n for n in order if n in left and n != name],
                             jobs)
                    bars[name] = study_progress(name) if study_progress else None
                elif kind == "progress" and bars.get(name) is not None:
                    bars[name](a, b)
                elif kind == "done":
                    left.discard(name)
                    results[name] = {"wall_time_s": a, "headline": b}
                    finish(name, a)
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    return results


def write_reports(out_dir, names=None, quick: bool = False, progress=None,
                  study_progress=None, slow_demos: bool = False, jobs: int = 1) -> dict:
    """Run studies and write their reports under ``out_dir``.

    Each study folder, and ``index.html``, is written to a temporary path first and moved
    into place, so an interrupted run leaves the previous report intact.

    Parameters
    ----------
    out_dir : path
    names : sequence of str, optional
        Studies to run (default: all registered).
    quick : bool
        Fewer and shorter runs, and draft PNG figures only (72 dpi, no SVG).
    progress : callable, optional
        ``progress(message)`` for status lines: which study runs (k of n), and an estimate
        of the time left from the wall times of the report already in ``out_dir``
        (:func:`previous_wall_time`).
    study_progress : callable, optional
        ``study_progress(name)`` returning a ``progress(done, total)`` callable for that
        study (a progress bar), or None.
    slow_demos : bool
        Also run the slow demonstrations that studies leave out by default (passed to the
        studies whose ``run`` takes a ``slow_demos`` keyword; their reports mark what
        was not run).
    jobs : int
        Studies run at once, each in a worker process of its own (``spawn``), the longest
        first; 1 runs them one after the other in this process. Studies registered at run
        time run in this process first (:func:`runs_in_worker`). Every study computes the
        same numbers whatever ``jobs`` is: each runs the same code on the same seeds.

    Returns
    -------
    dict
        study name -> ``{"wall_time_s", "headline"}``, in the order of ``names``.
    """
    out_dir = Path(out_dir)
    names = list(STUDIES) if not names else list(names)
    unknown = [n for n in names if n not in STUDIES]
    if unknown:
        raise ValueError(f"unknown study {unknown[0]!r}; available: {sorted(STUDIES)}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs = {jobs!r} must be an integer >= 1")
    out_dir.mkdir(parents=True, exist_ok=True)
    done = {}
    expected = {n: previous_wall_time(out_dir, n, quick) for n in names}
    started = [0]
    mode = " (quick)" if quick else ""

    def announce(name, remaining, workers=1):
        started[0] += 1
        if progress:
            progress(f"[{started[0]}/{len(names)}] study {name}: running{mode}"
                     f"{_expectation(expected, remaining, workers)} ...")

    def finish(name, wall):
        if progress:
            progress(f"study {name}: done in {wall:.1f} s -> {out_dir / name}")

    in_workers = [n for n in names if jobs > 1 and runs_in_worker(STUDIES[n])]
    if len(in_workers) < 2:
        in_workers = []
    here = [n for n in names if n not in in_workers]
    for k, name in enumerate(here):
        announce(name, here[k:] + in_workers)
        res = _run_and_write(STUDIES[name], out_dir, quick, slow_demos,
                             study_progress(name) if study_progress else None)
        done[name] = res
        finish(name, res["wall_time_s"])
    if in_workers:
        done.update(_run_parallel(in_workers, out_dir, quick, slow_demos,
                                  min(jobs, len(in_workers)),
                                  order_times(out_dir, in_workers, quick), announce, finish,
                                  study_progress, progress or (lambda message: None)))
    done = {n: done[n] for n in names}
    entries = []
    for name in STUDIES:
        folder = out_dir / name
        if (folder / "report.md").is_file():
            try:
                timing = json.loads((folder / "timing.json").read_text())
            except (OSError, ValueError):
                timing = {}
            entries.append((name, STUDIES[name].title, timing.get("headline", ""),
                            float(timing.get("study_wall_time_s", 0.0))))
    fd, tmp_index = tempfile.mkstemp(prefix=".index-", suffix=".html", dir=out_dir)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(_index_html(out_dir, entries))
        os.chmod(tmp_index, 0o644)
        os.replace(tmp_index, out_dir / "index.html")
    finally:
        if os.path.exists(tmp_index):
            os.remove(tmp_index)
    return done
