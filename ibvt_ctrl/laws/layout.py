"""The controller's state layout: one table, from which everything else is derived.

:data:`STATE_BLOCKS` lists the blocks a controller state vector can hold, in order, with
the part of the controller that needs each and its entries' names. A controller's
:class:`ControllerLayout` keeps the blocks its parts need (blocks whose size depends on
the options, like the Kalman VSE's state of 4 or 6 and its covariance, are sized when the
layout is built); :class:`~ibvt_ctrl.laws.controller.ControllerCore` names its states,
splits and joins its state vectors, and hands the compiled step
(:func:`~ibvt_ctrl.laws.step.controller_step`) the block offsets, all from it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["STATE_BLOCKS", "VSE_STATE_LABELS", "StateBlock", "ControllerLayout"]

#: Names of the Kalman VSE's state entries (the first 4 or 6 are used).
VSE_STATE_LABELS = ("x", "y", "theta1", "theta2", "theta_dot1", "theta_dot2")


def _vse_x_names(dims):
    return tuple(f"vse_{a}" for a in VSE_STATE_LABELS[:dims["vse"]])


def _vse_P_names(dims):
    n = dims["vse"]
    return tuple(f"vse_P{i}{j}" for i in range(n) for j in range(n))


def _w_hist_names(dims):
    return tuple(f"{a}_lag{i + 1}" for i in range(dims["latency"]) for a in ("w1", "w2", "dt"))


def _do_cov_names(dims):
    return tuple(f"{o}_{c}{k}" for o in ("eso1", "eso2") for c in ("p11", "p12", "p22")
                 for k in (1, 2))


#: The blocks of a controller state, in order: (block, the part that needs it, names of
#: its entries as a tuple or as a function of the Kalman VSE's state dimension n).
#: Parts: ``bound_estimator`` (δ̂, eq. 19), ``reference_trajectory`` (s_r) and
#: ``visual_observer`` (ŝ, η̂ of the visual ESO) of :mod:`.robust`,
#: ``visual_kalman`` (the Kalman VSE),
#: ``disturbance_observers`` (ESOs 25, 34 or Kalman observers), ``kalman_observers``
#: (their covariances), ``None`` (every controller: the derivative-estimate memories),
#: ``measurement_gate`` (the rejections in a row of the gated measurement path) and
#: ``latency_compensation`` (the wheel speeds and intervals of the last N frames) of
#: :mod:`.measurement`. A block of sizes that depend on the options takes ``dims``:
#: ``{"vse": n, "latency": N}``.
STATE_BLOCKS = (
    ("delta_hat", "bound_estimator", ("delta_hat1", "delta_hat2")),
    ("s_ref", "reference_trajectory", ("s_ref1", "s_ref2")),
    ("s_hat", "visual_observer", ("s_hat1", "s_hat2")),
    ("eta_hat", "visual_observer", ("eta_hat1", "eta_hat2")),
    ("vse_x", "visual_kalman", _vse_x_names),
    ("vse_P", "visual_kalman", _vse_P_names),
    ("x1_hat", "disturbance_observers", ("x1_hat1", "x1_hat2")),
    ("eps_hat", "disturbance_observers", ("eps_hat1", "eps_hat2")),
    ("z1_hat", "disturbance_observers", ("z1_hat1", "z1_hat2")),
    ("d_hat", "disturbance_observers", ("d_hat1", "d_hat2")),
    ("do_cov", "kalman_observers", _do_cov_names),
    ("w_mem", None, ("w_mem1", "w_mem2")),
    ("tau_mem", None, ("tau_mem1", "tau_mem2")),
    ("gate_count", "measurement_gate", ("gate_rejects", "gate_scale", "gate_gap")),
    ("g_hat", "gate_predictor", ("g_hat1", "g_hat2")),
    ("g_eta", "gate_predictor", ("g_eta1", "g_eta2")),
    ("w_hist", "latency_compensation", _w_hist_names),
)

#: Block names in table order.
STATE_BLOCK_NAMES = tuple(b[0] for b in STATE_BLOCKS)


@dataclass(frozen=True)
class StateBlock:
    """One block of a controller state vector: ``state[offset:offset + size]``."""

    name: str
    offset: int
    names: tuple

    @property
    def size(self) -> int:
        return len(self.names)


class ControllerLayout:
    """The state layout of one controller.

    Parameters
    ----------
    parts : set of str
        The parts the controller has (``"bound_estimator"``, ``"reference_trajectory"``,
        ``"visual_observer"``, ``"visual_kalman"``, ``"disturbance_observers"``,
        ``"kalman_observers"``).
    vse_dim : int
        State dimension of the Kalman VSE (4 or 6; ignored without ``visual_kalman``).
    latency_frames : int
        Known camera latency N in frames (sizes ``w_hist``; ignored without
        ``latency_compensation``).
    """

    def __init__(self, parts, vse_dim: int = 4, latency_frames: int = 0):
        known = {needs for _, needs, _ in STATE_BLOCKS if needs is not None}
        unknown = set(parts) - known
        if unknown:
            raise ValueError(f"controller parts {sorted(unknown)} are not among "
                             f"{sorted(known)}")
        blocks, offset = [], 0
        for name, needs, names in STATE_BLOCKS:
            if needs is not None and needs not in parts:
                continue
            labels = tuple(names({"vse": vse_dim, "latency": latency_frames})
                           if callable(names) else names)
            blocks.append(StateBlock(name, offset, labels))
            offset += len(labels)
        self.blocks = tuple(blocks)
        self._by_name = {b.name: b for b in blocks}
        self.size = offset
        self.state_names = tuple(n for b in blocks for n in b.names)
        self.vse_dim = vse_dim if "visual_kalman" in parts else 0

    def has(self, name: str) -> bool:
        """True if the layout holds block ``name``."""
        return name in self._by_name

    def offset(self, name: str) -> int:
        """Offset of block ``name`` in the state vector; -1 if the layout has no such
        block (what the compiled step is told)."""
        b = self._by_name.get(name)
        return -1 if b is None else b.offset

    def split(self, state) -> dict:
        """The blocks of ``state`` (..., size) as views ``(..., block size)`` by name;
        the Kalman VSE covariance ``vse_P`` as ``(..., n, n)``."""
        state = np.asarray(state, dtype=float)
        if state.shape[-1] != self.size:
            raise ValueError(f"controller state has {state.shape[-1]} entries; this "
                             f"controller has {self.size}: {self.state_names}")
        parts = {b.name: state[..., b.offset:b.offset + b.size] for b in self.blocks}
        if "vse_P" in parts:
            n = self.vse_dim
            parts["vse_P"] = parts["vse_P"].reshape(state.shape[:-1] + (n, n))
        return parts

    def join(self, parts: dict, batch_shape=None) -> np.ndarray:
        """A state vector ``batch_shape + (size,)`` from blocks by name (``vse_P`` as
        ``(..., n, n)``); a block left out, or given as None, is zero. ``batch_shape``
        defaults to the leading shape of the blocks given."""
        unknown = {k for k, v in parts.items() if v is not None} - set(self._by_name)
        if unknown:
            raise ValueError(f"state blocks {sorted(unknown)} are not in this controller's "
                             f"layout {[b.name for b in self.blocks]}")
        values = {}
        for name, value in parts.items():
            if value is None:
                continue
            v = np.asarray(value, dtype=float)
            if name == "vse_P":
                v = v.reshape(v.shape[:-2] + (self._by_name[name].size,))
            values[name] = v
        if batch_shape is None:
            batch_shape = next(iter(values.values())).shape[:-1] if values else ()
        state = np.zeros(tuple(batch_shape) + (self.size,))
        for name, v in values.items():
            b = self._by_name[name]
            state[..., b.offset:b.offset + b.size] = v
        return state
