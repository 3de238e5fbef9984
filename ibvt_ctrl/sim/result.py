"""One result type for every simulation engine."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["SimulationResult"]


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
