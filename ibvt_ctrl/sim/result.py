"""One result type for every simulation engine."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["SimulationResult", "window_metrics"]


def window_metrics(t, e_px, u, t_from) -> dict:
    """Steady-state metrics of R runs from their sample-time traces: the one definition
    behind :func:`~ibvt_ctrl.analysis.metrics.steady_state_metrics` and the compiled
    batch engine.

    Parameters
    ----------
    t : ndarray (n_t,)
        Sample times [s].
    e_px : ndarray (R, n_t, 2)
        Image error e1 [px].
    u : ndarray (R, n_t, 2)
        Motor voltages [V].
    t_from : ndarray (R,)
        Start of each run's window [s] (samples with t >= t_from - 1e-12 are in it).

    Returns
    -------
    dict of str to ndarray (R,)
        ``max_abs_error_px_x``/``_y`` and ``rms_error_px_x``/``_y`` over the window,
        ``max_abs_voltage_V`` over the run, ``max_abs_voltage_ss_V`` over the window and
        ``voltage_total_variation_V``, ``Σ|u[k+1] - u[k]|`` over both motors and the
        window.

    Raises
    ------
    ValueError
        A run's window holds no sample.
    """
    t = np.asarray(t, dtype=float)
    e_px = np.asarray(e_px, dtype=float)
    u = np.asarray(u, dtype=float)
    t_from = np.asarray(t_from, dtype=float)
    win = t[None, :] >= t_from[:, None] - 1e-12
    cnt = np.count_nonzero(win, axis=1)
    if np.any(cnt == 0):
        r = int(np.argmin(cnt))
        raise ValueError(f"t_from = {t_from[r]!r} s is after the end of the run ({t[-1]} s)")
    ew = np.where(win[:, :, None], e_px, 0.0)
    absu = np.abs(u)
    both = (win[:, 1:] & win[:, :-1])[:, :, None]
    return {"max_abs_error_px_x": np.max(np.abs(ew[:, :, 0]), axis=1),
            "max_abs_error_px_y": np.max(np.abs(ew[:, :, 1]), axis=1),
            "rms_error_px_x": np.sqrt(np.sum(ew[:, :, 0] ** 2, axis=1) / cnt),
            "rms_error_px_y": np.sqrt(np.sum(ew[:, :, 1] ** 2, axis=1) / cnt),
            "max_abs_voltage_V": np.max(absu, axis=(1, 2)),
            "max_abs_voltage_ss_V": np.max(np.where(win[:, :, None], absu, 0.0), axis=(1, 2)),
            "voltage_total_variation_V": np.sum(np.where(both, np.abs(np.diff(u, axis=1)), 0.0),
                                                axis=(1, 2))}


@dataclass(frozen=True)
class SimulationResult:
    """Time histories of named signals (SI units) from one simulation.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Output times [s].
    signals : dict of str to ndarray, shape (N,)
        Every state, output and input the engine recorded, by signal name
        (``x``, ``y``, ``Z``, ``w1``, ..., ``u1``, ``theta1``, ...).
    scenario : Scenario
        The scenario that was simulated.
    controller : str
        Controller name, or ``"open-loop"``.
    engine : str
        Engine name.
    wall_time_s : float
        Wall-clock time of the simulation [s].
    """

    t: np.ndarray
    signals: dict
    scenario: object
    controller: str
    engine: str
    wall_time_s: float = 0.0
    info: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(f"no signal {name!r} in this result; it has "
                           f"{', '.join(sorted(self.signals))}") from None

    @property
    def label(self) -> str:
        """A short description for legends: controller, engine, period and, for the
        adaptive controller, the sgn boundary layer ϵ."""
        parts = [self.engine]
        period = self.info.get("period")
        if period is not None:
            parts.append(f"{1e3 * period:g} ms")
        if self.controller == "adaptive-eso":
            eps = self.scenario.controller_params.gains.sgn_boundary_layer
            parts.append(f"ϵ = {eps:g} m" if eps > 0 else "exact sgn")
        return f"{self.controller} ({', '.join(parts)})"

    @property
    def names(self) -> tuple:
        """Names of the recorded signals."""
        return tuple(self.signals)

    def stack(self, names) -> np.ndarray:
        """Signals ``names`` as the columns of an ``(N, len(names))`` array."""
        return np.stack([self[n] for n in names], axis=-1)

    @property
    def s(self) -> np.ndarray:
        """Image point ``[x, y]`` [m], shape (N, 2)."""
        return self.stack(("x", "y"))

    @property
    def s_px(self) -> np.ndarray:
        """Image point [px], shape (N, 2)."""
        return self.scenario.params.camera.to_px(self.s)

    @property
    def e1_px(self) -> np.ndarray:
        """Tracking error ``e1 = s - s_d`` (eq. 15) [px], shape (N, 2)."""
        return self.s_px - np.asarray(self.scenario.sd_px)
