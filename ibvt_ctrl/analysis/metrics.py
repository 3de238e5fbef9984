"""Performance metrics of a closed-loop run (pixels at the edge, docs/design.md §1.1, §7.2)."""
from __future__ import annotations

import numpy as np

from ..sim.result import SimulationResult, window_metrics

__all__ = ["steady_state_metrics", "total_variation"]


def total_variation(u) -> np.ndarray:
    """Total variation ``Σ|u[k+1] - u[k]|`` per column of ``u`` (N, m) [V]: voltage chatter."""
    u = np.asarray(u, dtype=float)
    return np.sum(np.abs(np.diff(u, axis=0)), axis=0)


def steady_state_metrics(res: SimulationResult, t_from: float | None = None) -> dict:
    """Steady-state tracking metrics of one run.

    Parameters
    ----------
    res : SimulationResult
    t_from : float, optional
        Start of the steady-state window [s]; default ``res.scenario.steady_state_start``
        (5 s of the paper's 20 s, docs/design.md §4.10).

    Returns
    -------
    dict
        ``max_abs_error_px`` and ``rms_error_px`` (each ``{"x", "y"}``) over t >= t_from,
        ``max_abs_voltage_V`` over the whole run, ``max_abs_voltage_ss_V`` and
        ``voltage_total_variation_V`` (sum over both motors) over the window, and
        ``steady_state_from_s``.
    """
    t0 = res.scenario.steady_state_start if t_from is None else float(t_from)
    m = {k: float(v[0]) for k, v in window_metrics(res.t, res.e1_px[None],
                                                    res.stack(("u1", "u2"))[None],
                                                    np.array([t0])).items()}
    return {
        "max_abs_error_px": {"x": m["max_abs_error_px_x"], "y": m["max_abs_error_px_y"]},
        "rms_error_px": {"x": m["rms_error_px_x"], "y": m["rms_error_px_y"]},
        "max_abs_voltage_V": m["max_abs_voltage_V"],
        "max_abs_voltage_ss_V": m["max_abs_voltage_ss_V"],
        "voltage_total_variation_V": m["voltage_total_variation_V"],
        "steady_state_from_s": t0,
    }
