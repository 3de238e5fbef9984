"""Exogenous signals built from analytic terms.

Signals are data (frozen dataclasses), not closures: they can be pickled to worker
processes, written to and read from configuration files, differentiated exactly, and
evaluated on a time array of any shape.

A :class:`Signal` is one channel, a sum of terms; a :class:`VectorSignal` stacks channels
along the last axis. The paper's θ(t), ε(t) and d̄(t) (§IV) are VectorSignals of
:class:`Harmonic` and :class:`Exponential` terms.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .validation import real_number

__all__ = ["Constant", "Ramp", "Harmonic", "Exponential", "Step", "Signal", "VectorSignal"]


@dataclass(frozen=True)
class Constant:
    """``value`` for all t."""

    value: float

    def __post_init__(self):
        object.__setattr__(self, "value", real_number("Constant", "value", self.value))

    def __call__(self, t):
        return np.full(np.shape(t), self.value)

    def derivative(self) -> "Constant":
        return Constant(0.0)


@dataclass(frozen=True)
class Ramp:
    """``slope · t`` (add a :class:`Constant` for an offset)."""

    slope: float

    def __post_init__(self):
        object.__setattr__(self, "slope", real_number("Ramp", "slope", self.slope))

    def __call__(self, t):
        return self.slope * np.asarray(t, dtype=float)

    def derivative(self) -> "Constant":
        return Constant(self.slope)


@dataclass(frozen=True)
class Harmonic:
    """``amplitude · sin(frequency · t + phase)``, or ``cos`` when ``cosine`` is true.

    ``frequency`` in rad/s, ``phase`` in rad.
    """

    amplitude: float
    frequency: float
    phase: float = 0.0
    cosine: bool = False

    def __post_init__(self):
        for name in ("amplitude", "frequency", "phase"):
            object.__setattr__(self, name, real_number("Harmonic", name, getattr(self, name)))
        object.__setattr__(self, "cosine", bool(self.cosine))

    def __call__(self, t):
        arg = self.frequency * np.asarray(t, dtype=float) + self.phase
        return self.amplitude * (np.cos(arg) if self.cosine else np.sin(arg))

    def derivative(self) -> "Harmonic":
        # d/dt a sin(wt+p) = a w cos(wt+p);  d/dt a cos(wt+p) = -a w sin(wt+p)
        sign = -1.0 if self.cosine else 1.0
        return Harmonic(sign * self.amplitude * self.frequency, self.frequency, self.phase,
                        cosine=not self.cosine)


@dataclass(frozen=True)
class Exponential:
    """``amplitude · exp(-rate · t)``, ``rate`` in 1/s."""

    amplitude: float
    rate: float

    def __post_init__(self):
        for name in ("amplitude", "rate"):
            object.__setattr__(self, name, real_number("Exponential", name, getattr(self, name)))

    def __call__(self, t):
        return self.amplitude * np.exp(-self.rate * np.asarray(t, dtype=float))

    def derivative(self) -> "Exponential":
        return Exponential(-self.rate * self.amplitude, self.rate)


@dataclass(frozen=True)
class Step:
    """``amplitude`` for ``t >= time`` [s], 0 before (a manoeuvre)."""

    amplitude: float
    time: float

    def __post_init__(self):
        for name in ("amplitude", "time"):
            object.__setattr__(self, name, real_number("Step", name, getattr(self, name)))

    def __call__(self, t):
        return np.where(np.asarray(t, dtype=float) >= self.time, self.amplitude, 0.0)

    def derivative(self):
        raise ValueError(f"Step(amplitude={self.amplitude}, time={self.time}) has no "
                         f"derivative (it is discontinuous); a world-frame target position "
                         f"must be made of differentiable terms")


_TERM_TYPES = (Constant, Ramp, Harmonic, Exponential, Step)


@dataclass(frozen=True)
class Signal:
    """One scalar channel: the sum of its ``terms`` (no terms: identically zero)."""

    terms: tuple = ()

    def __post_init__(self):
        terms = tuple(self.terms)
        for k, term in enumerate(terms):
            if not isinstance(term, _TERM_TYPES):
                raise ValueError(f"Signal.terms[{k}] = {term!r} is not one of "
                                 f"{', '.join(c.__name__ for c in _TERM_TYPES)}")
        object.__setattr__(self, "terms", terms)

    def __call__(self, t):
        out = np.zeros(np.shape(t))
        for term in self.terms:
            out = out + term(t)
        return out

    def derivative(self) -> "Signal":
        return Signal(tuple(term.derivative() for term in self.terms
                            if not isinstance(term, Constant)))

    def bound(self) -> float:
        """An upper bound of ``|signal(t)|`` for t >= 0 (sum of the terms' magnitudes)."""
        total = 0.0
        for term in self.terms:
            if isinstance(term, Ramp) and term.slope != 0.0:
                return math.inf
            total += abs(getattr(term, "value", getattr(term, "amplitude", 0.0)))
        return total


@dataclass(frozen=True)
class VectorSignal:
    """Channels stacked on the last axis: ``sig(t)`` has shape ``np.shape(t) + (n,)``."""

    channels: tuple

    def __post_init__(self):
        chans = tuple(ch if isinstance(ch, Signal) else Signal(tuple(ch)) for ch in self.channels)
        if not chans:
            raise ValueError("VectorSignal.channels is empty; give at least one channel")
        object.__setattr__(self, "channels", chans)

    @classmethod
    def zeros(cls, n: int) -> "VectorSignal":
        """n channels that are identically zero."""
        return cls(tuple(Signal() for _ in range(int(n))))

    @classmethod
    def constant(cls, values) -> "VectorSignal":
        """Constant channels with the given values."""
        return cls(tuple(Signal((Constant(v),)) for v in np.ravel(values)))

    @property
    def size(self) -> int:
        return len(self.channels)

    def __call__(self, t):
        return np.stack([ch(t) for ch in self.channels], axis=-1)

    def derivative(self) -> "VectorSignal":
        return VectorSignal(tuple(ch.derivative() for ch in self.channels))

    def bound(self) -> np.ndarray:
        """Per-channel upper bound of the magnitude, t >= 0."""
        return np.array([ch.bound() for ch in self.channels])
