"""The size of a simulation, known before it starts, and the limits it must stay within.

A scenario that passes validation can still ask for more than any machine has: ``dt =
1e-9`` (a typo for 1e-3) makes 2e10 frames in 20 s, ``t_final = 1e9`` as many. Every
engine, batch and sweep computes what it will hold (:func:`run_size`) and refuses, with one
line naming the keys and the size, before it allocates anything (:func:`check_size`):

- at most :data:`MAX_FRAMES_PER_RUN` camera frames (controller periods) per run and
  :data:`MAX_SUBSTEPS_PER_RUN` RK4 substeps (a run of that size takes minutes; a larger one
  would not end in a session);
- at most :func:`memory_limit_bytes` of memory: the arrays a run holds while it runs (its
  traces at the full rate and its exogenous inputs on the half-step grid) times the runs
  held at once, plus the traces a batch keeps. The limit is half the machine's physical
  memory, or ``IBVT_CTRL_MEMORY_LIMIT_GB`` when set.

The byte counts are those of the arrays the engines allocate (float64), not of the
interpreter's overheads; they bound what matters, the arrays that grow with the run.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

__all__ = ["MAX_FRAMES_PER_RUN", "MAX_SUBSTEPS_PER_RUN", "MEMORY_LIMIT_ENV", "RunSize",
           "memory_limit_bytes", "run_size", "check_size"]

#: Camera frames per run [-]: 1e8 (a ten-day run at 10 ms; about ten minutes compiled).
MAX_FRAMES_PER_RUN = 100_000_000
#: RK4 substeps per run [-]: 1e9.
MAX_SUBSTEPS_PER_RUN = 1_000_000_000
#: Environment variable: the memory limit in GiB (default: half the physical memory).
MEMORY_LIMIT_ENV = "IBVT_CTRL_MEMORY_LIMIT_GB"

_GIB = 2.0 ** 30


def memory_limit_bytes() -> int:
    """The memory a simulation may take [bytes]: ``IBVT_CTRL_MEMORY_LIMIT_GB`` GiB, or half
    the machine's physical memory (16 GiB where the system does not say).

    Raises
    ------
    ValueError
        ``IBVT_CTRL_MEMORY_LIMIT_GB`` is not a number > 0.
    """
    env = os.environ.get(MEMORY_LIMIT_ENV)
    if env:
        try:
            gb = float(env)
        except ValueError:
            gb = float("nan")
        if not gb > 0 or gb == float("inf"):
            raise ValueError(f"{MEMORY_LIMIT_ENV} = {env!r} must be a number of GiB > 0")
        return int(gb * _GIB)
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = 32 * 2**30
    return int(total // 2)


@dataclass(frozen=True)
class RunSize:
    """What a simulation will hold.

    Attributes
    ----------
    frames : int
        Camera frames (controller periods) per run, ``t_final / dt``.
    substeps : int
        RK4 substeps per run.
    trace_bytes : int
        Full-rate traces one run holds while it runs [bytes].
    input_bytes : int
        Its exogenous inputs on the half-step grid [bytes].
    held_runs : int
        Runs held at once (a batch's chunk, the workers of a sweep; 1 for a single run).
    input_copies : int
        Copies of the inputs held at once (runs on the same signals share one).
    kept_bytes : int
        Traces kept after the runs [bytes] (a batch with ``keep="traces"``; 0 otherwise).
    """

    frames: int
    substeps: int
    trace_bytes: int
    input_bytes: int
    held_runs: int = 1
    input_copies: int = 1
    kept_bytes: int = 0
    #: ``t_final / dt`` as computed (inf where it overflows; ``frames`` is then capped).
    ratio: float = 0.0

    @property
    def run_bytes(self) -> int:
        """One run's traces and inputs [bytes]."""
        return self.trace_bytes + self.input_bytes

    @property
    def total_bytes(self) -> int:
        """All of it [bytes]."""
        return (self.trace_bytes * self.held_runs + self.input_bytes * self.input_copies
                + self.kept_bytes)


#: Frames counted at most (a larger count is refused anyway; this keeps ``int`` finite).
_FRAMES_CAP = 2**62


def run_size(t_final: float, dt: float, n_sub: int, n_states: int, n_outputs: int, *,
             held_runs: int = 1, input_copies: int | None = None, kept_rows: int = 0,
             n_runs: int = 1) -> RunSize:
    """The size of a run of ``t_final`` [s] at frames of ``dt`` [s] with ``n_sub`` RK4
    substeps each, ``n_states`` plant states and ``n_outputs`` controller outputs;
    ``held_runs`` at once with ``input_copies`` copies of the inputs (default: one per
    held run), and ``kept_rows`` rows of traces kept for each of ``n_runs`` runs (a
    batch's decimated traces)."""
    ratio = float(t_final) / float(dt)
    frames = int(round(ratio)) if ratio < _FRAMES_CAP else _FRAMES_CAP
    substeps = min(frames * int(n_sub), _FRAMES_CAP)
    row = (n_states + n_outputs + 3 + 9) * 8         # states, outputs, measured, bookkeeping
    inputs = (2 * substeps + 1) * 8 * 8              # 6 exogenous + 2 target columns, float64
    kept = int(kept_rows) * int(n_runs) * (n_states + n_outputs + 3) * 8
    copies = int(held_runs) if input_copies is None else int(input_copies)
    return RunSize(frames, substeps, (frames + 1) * row, inputs, int(held_runs), copies, kept,
                   ratio)


def _fmt_bytes(b: float) -> str:
    return f"{b / _GIB:.3g} GiB" if b >= 0.1 * _GIB else f"{b / 2**20:.3g} MiB"


def check_size(size: RunSize, *, keys: str = "t_final / dt", metrics_only: bool = False,
               fewer_at_once: bool = False) -> None:
    """Refuse a simulation beyond the limits, in one line naming ``keys`` and the size.

    Parameters
    ----------
    size : RunSize
    keys : str
        The scenario keys that set the size, for the message.
    metrics_only : bool
        The caller could keep metrics only (a batch with traces): say so.
    fewer_at_once : bool
        The caller could hold fewer runs at once (fewer threads or workers): say so.

    Raises
    ------
    ValueError
        Too many frames or substeps per run, or more memory than :func:`memory_limit_bytes`.
    """
    if size.frames > MAX_FRAMES_PER_RUN:
        raise ValueError(f"{keys} = {max(size.frames, size.ratio):.3g} frames per run; at most "
                         f"{MAX_FRAMES_PER_RUN:.0e}: raise dt or shorten t_final")
    if size.substeps > MAX_SUBSTEPS_PER_RUN:
        raise ValueError(f"{keys} × substeps = {size.substeps:.3g} RK4 substeps per run; at "
                         f"most {MAX_SUBSTEPS_PER_RUN:.0e}: shorten t_final or raise "
                         f"max_substep")
    limit = memory_limit_bytes()
    if size.total_bytes > limit:
        what = (f"{_fmt_bytes(size.run_bytes)} of traces and inputs per run"
                + (f" × {size.held_runs} runs at once (inputs × {size.input_copies})"
                   if size.held_runs > 1 else "")
                + (f" + {_fmt_bytes(size.kept_bytes)} of kept traces" if size.kept_bytes
                   else ""))
        hint = (", or keep metrics only (or decimate)" if metrics_only else "") + (
            ", or run fewer at once (threads, workers)" if fewer_at_once and size.held_runs > 1
            else "")
        raise ValueError(f"{keys} = {size.frames:.3g} frames per run, {what}; at most "
                         f"{_fmt_bytes(limit)} ({MEMORY_LIMIT_ENV} or half this machine's "
                         f"memory): raise dt or shorten t_final{hint}")
