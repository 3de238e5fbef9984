"""Loop transfers and robustness margins of the linearized closed loop.

The loop is cut at a signal (the motor voltages ``u1, u2`` where they enter the motors,
or the wheel torques ``tau1, tau2`` where they enter the robot dynamics): the consumers
of the cut signal read an injected copy ``<name>_in`` instead. With ``G`` the transfer
from the injected copy to the signal itself, python-control's convention (negative
feedback, ``u_in = -y`` closes the loop) gives the loop transfer ``L = -G``; the closed
loop poles are the zeros of ``det(I + L)``.

Numerics. The loop transfer's state-space realization is badly scaled: the nonzero entries
of ``[A B; C D]`` of the loop cut at ``u1`` span 24 decades (the controller block's own
linearization has entries from 7e-15 to 5e9). ``ct.frequency_response`` evaluates a
state-space system with slycot's TB05AD without balancing (an orthogonal Hessenberg
reduction of ``A``), and on this realization it returns round-off at low frequency: at the
u1 cut its relative error is about 1 at 0.01 and 1 rad/s (|L(j1)| is 122.6) and 8e-2 at
20 rad/s. The margins are therefore computed with ``ct.frequency_response`` on
:func:`balanced_realization` (an exact power-of-two diagonal similarity that balances the
system matrix ``[A B; C 0]``; balancing ``A`` alone is not enough for the cut at both
torques), by :func:`balanced_frequency_response` and :func:`balanced_loop_response`, and
passed to ``ct.stability_margins`` as ``ct.frd`` data.
:func:`loop_frequency_response` composes the same response block by block (each block's
``C(jωI-A)⁻¹B + D`` by a linear solve, then the interconnection solved per frequency); it is
independent of the realization of the interconnected loop and is kept as the cross-check
(``tests/test_margins.py``). Measurements and a reproducer: ``docs/analysis.md``. Closed-loop
stability is checked separately from eigenvalues of the state-space loop
(:func:`closed_loop_is_stable`).

Camera latency is a delay on the camera outputs ``x, y, Z`` as the controller reads them,
approximated by :func:`control.pade` (in the state-space loop and in the frequency
response alike).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np
import scipy.linalg

__all__ = [
    "DEFAULT_OMEGA",
    "SisoMargins",
    "delay_block",
    "loop_transfer",
    "balanced_realization",
    "balanced_frequency_response",
    "balanced_loop_response",
    "frequency_response",
    "loop_frequency_response",
    "siso_margins",
    "loop_at_a_time",
    "disk_margin",
    "closed_loop_is_stable",
    "mimo_delay_margin",
    "camera_latency_margin",
]

#: Frequency grid for the margins [rad/s].
DEFAULT_OMEGA = np.logspace(-2, 4, 3000)

_BLOCK_ORDER = ("camera", "robot", "motor", "controller")
_CAMERA_SIGNALS = ("x", "y", "Z")


def _check_latency(latency, order):
    if not (np.isfinite(latency) and latency >= 0):
        raise ValueError(f"latency = {latency!r} must be finite and >= 0 [s]")
    if int(order) < 1:
        raise ValueError(f"pade_order = {order!r} must be >= 1")


def delay_block(signals, latency: float, order: int = 3, *, name: str = "latency"):
    """A Padé approximation (:func:`control.pade`, ``order``) of a pure delay
    ``latency`` [s] on each of ``signals``: inputs ``signals``, outputs
    ``<signal>_delayed``; the identity for ``latency = 0``."""
    _check_latency(latency, order)
    n = len(signals)
    outs = [f"{s}_delayed" for s in signals]
    if latency == 0.0:
        return ct.ss(np.zeros((0, 0)), np.zeros((0, n)), np.zeros((n, 0)), np.eye(n),
                     name=name, inputs=list(signals), outputs=outs)
    num, den = ct.pade(latency, int(order))
    sys = ct.append(*([ct.ss(ct.tf(num, den))] * n))
    return ct.ss(sys.A, sys.B, sys.C, sys.D, name=name, inputs=list(signals), outputs=outs,
                 states=[f"{name}_{k}" for k in range(sys.nstates)])


def _rename_inputs(sys: ct.StateSpace, mapping: dict) -> ct.StateSpace:
    ins = [mapping.get(n, n) for n in sys.input_labels]
    return ct.ss(sys.A, sys.B, sys.C, sys.D, name=sys.name, inputs=ins,
                 outputs=list(sys.output_labels), states=list(sys.state_labels))


def _prepare(blocks, cut, consumers, latency, pade_order):
    cut = list(cut)
    names = [n for n in _BLOCK_ORDER if n in blocks]
    all_outputs = {o for n in names for o in blocks[n].output_labels}
    for s in cut:
        if s not in all_outputs:
            raise ValueError(f"cut signal {s!r} is not an output of any block "
                             f"({sorted(all_outputs)})")
    consumers = names if consumers is None else list(consumers)
    for c in consumers:
        if c not in names:
            raise ValueError(f"consumer {c!r} is not one of the blocks {names}")
    _check_latency(latency, pade_order)
    mapping = {s: f"{s}_in" for s in cut}
    systems = []
    for n in names:
        sys = blocks[n]
        if n in consumers:
            sys = _rename_inputs(sys, mapping)
        if n == "controller" and latency > 0.0:
            sys = _rename_inputs(sys, {s: f"{s}_delayed" for s in _CAMERA_SIGNALS})
        systems.append(sys)
    if latency > 0.0:
        systems.append(delay_block(_CAMERA_SIGNALS, latency, pade_order))
    return cut, mapping, systems


def loop_transfer(blocks: dict, cut, consumers=None, *, latency: float = 0.0,
                  pade_order: int = 3) -> ct.StateSpace:
    """The loop transfer ``L = -G`` as a state-space system, loop cut at ``cut``.

    Use it for closed-loop eigenvalues (:func:`closed_loop_is_stable`); evaluate its
    frequency response on :func:`balanced_realization` (:func:`balanced_loop_response`),
    not on this realization directly (see the module notes).

    Parameters
    ----------
    blocks : dict
        Linear blocks by name (:func:`~ibvt_ctrl.analysis.linear.linear_blocks`).
    cut : sequence of str
        Signals to cut (``["u1", "u2"]``, ``["tau1", "tau2"]``, ``["u1"]``, ...).
    consumers : sequence of str, optional
        Blocks whose inputs are cut; default every block that reads the signal. For the
        wheel torques use ``["robot"]``: the controller keeps its torque measurement.
    latency : float
        Camera latency [s] on ``x, y, Z`` into the controller.
    pade_order : int
        Order of the Padé approximation of the latency.

    Returns
    -------
    ct.StateSpace
        Inputs ``<cut>_in``, outputs ``<cut>``.
    """
    cut, mapping, systems = _prepare(blocks, cut, consumers, latency, pade_order)
    ins = [mapping[s] for s in cut]
    G = ct.ss(ct.interconnect(systems, inplist=ins, inputs=ins, outlist=cut, outputs=cut,
                              check_unused=False))
    return ct.ss(G.A, G.B, -G.C, -G.D, inputs=ins, outputs=cut, name="L_" + "_".join(cut))


def balanced_realization(sys) -> ct.StateSpace:
    """The state-space system ``sys`` in balanced coordinates: a diagonal similarity of
    powers of two that equalizes the row and column norms of the system matrix.

    Parameters
    ----------
    sys : ct.StateSpace or ct.LTI
        A state-space system (anything :func:`control.ss` converts).

    Returns
    -------
    ct.StateSpace
        ``(T⁻¹AT, T⁻¹B, CT, D)`` with ``T = diag(t)``, the same labels, name and sampling
        time. ``t`` is the state part of :func:`scipy.linalg.matrix_balance` (no permutation)
        of the square, zero-padded ``[[A, B], [C, 0]]``; its entries are powers of two, so
        the similarity is exact in floating point and the transfer function is unchanged.

    Raises
    ------
    ValueError
        If ``A``, ``B``, ``C`` or ``D`` has a non-finite entry.

    Notes
    -----
    The inputs and outputs are not scaled (the input/output part of the balancing is
    discarded), so this is a state similarity only. Balancing ``A`` alone ignores ``B`` and
    ``C``: on the loop cut at both wheel torques it scales a state by 2⁻⁸⁶ and the balanced
    ``B``, ``C`` then span 63 decades (``docs/analysis.md``).
    """
    sys = ct.ss(sys)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    for label, M in (("A", A), ("B", B), ("C", C), ("D", D)):
        if not np.all(np.isfinite(M)):
            bad = float(M[~np.isfinite(M)].ravel()[0])
            raise ValueError(f"{label} of {sys.name!r} has a non-finite entry ({bad!r})")
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    if n == 0:
        t = np.ones(0)
    else:
        k = n + max(m, p)
        S = np.zeros((k, k))
        S[:n, :n], S[:n, n:n + m], S[n:n + p, :n] = A, B, C
        _, (scale, _) = scipy.linalg.matrix_balance(S, permute=False, separate=True)
        t = scale[:n]
    return ct.ss(A * t[None, :] / t[:, None], B / t[:, None], C * t[None, :], D, sys.dt,
                 name=sys.name, inputs=list(sys.input_labels),
                 outputs=list(sys.output_labels), states=list(sys.state_labels))


def balanced_frequency_response(sys, omega) -> np.ndarray:
    """``C(jωI - A)⁻¹B + D`` by :func:`control.frequency_response` on
    :func:`balanced_realization` of ``sys``.

    Parameters
    ----------
    sys : ct.StateSpace or ct.LTI
        A state-space system (anything :func:`control.ss` converts).
    omega : array_like, 1-D
        Frequencies [rad/s], any order.

    Returns
    -------
    ndarray, shape (len(omega), noutputs, ninputs)
        The response at each ``omega`` in the order given.

    Raises
    ------
    ValueError
        If ``omega`` is empty, not 1-D or not finite.
    """
    omega = np.asarray(omega, dtype=float)
    if omega.ndim != 1 or omega.size == 0 or not np.all(np.isfinite(omega)):
        raise ValueError(f"omega must be a non-empty 1-D array of finite frequencies; "
                         f"got shape {omega.shape}")
    bal = balanced_realization(sys)
    order = np.argsort(omega, kind="stable")
    # ct.frequency_response returns the response on the sorted frequencies.
    resp = ct.frequency_response(bal, omega, squeeze=False)
    if not np.array_equal(np.asarray(resp.omega), omega[order]):
        raise RuntimeError("ct.frequency_response returned other frequencies than asked for")
    out = np.empty((omega.size, bal.noutputs, bal.ninputs), dtype=complex)
    out[order] = np.moveaxis(np.asarray(resp.complex), -1, 0)
    return out


def balanced_loop_response(blocks: dict, cut, consumers=None, omega=None, *,
                           latency: float = 0.0, pade_order: int = 3) -> np.ndarray:
    """``L(jω)`` with the loop cut at ``cut``: :func:`balanced_frequency_response` of
    :func:`loop_transfer` (arguments as :func:`loop_transfer`; ``omega`` default
    :data:`DEFAULT_OMEGA`). The frequency response the margins use.

    Returns
    -------
    ndarray, shape (len(omega), m, m)
    """
    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    L = loop_transfer(blocks, cut, consumers, latency=latency, pade_order=pade_order)
    return balanced_frequency_response(L, omega)


def frequency_response(sys: ct.StateSpace, omega) -> np.ndarray:
    """``C(jωI - A)⁻¹B + D`` of a state-space system by a (batched) linear solve per
    frequency, shape ``(len(omega), noutputs, ninputs)``: the per-block evaluation of
    :func:`loop_frequency_response` (independent of python-control's)."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    omega = np.asarray(omega, dtype=float)
    n = A.shape[0]
    if n == 0:
        return np.broadcast_to(D.astype(complex), (omega.size,) + D.shape).copy()
    M = 1j * omega[:, None, None] * np.eye(n) - A
    X = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (omega.size,) + B.shape))
    return C @ X + D


def loop_frequency_response(blocks: dict, cut, consumers=None, omega=None, *,
                            latency: float = 0.0, pade_order: int = 3) -> np.ndarray:
    """``L(jω) = -G(jω)`` with the loop cut at ``cut``, composed from the blocks'
    frequency responses (arguments as :func:`loop_transfer`): the cross-check of
    :func:`balanced_loop_response`, independent of the interconnected realization.

    Returns
    -------
    ndarray, shape (len(omega), m, m)
    """
    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    cut, mapping, systems = _prepare(blocks, cut, consumers, latency, pade_order)
    out_index, producer = {}, {}
    for sys in systems:
        for o in sys.output_labels:
            producer.setdefault(o, sys.name)
            out_index.setdefault((sys.name, o), len(out_index))
    ny = len(out_index)
    nu = sum(block.ninputs for block in systems)
    m = len(cut)
    K = np.zeros((nu, ny))      # block inputs <- block outputs
    E = np.zeros((nu, m))       # block inputs <- injected cut signals
    r = 0
    for sys in systems:
        for i, inp in enumerate(sys.input_labels):
            if inp in mapping.values():
                E[r + i, [mapping[s] for s in cut].index(inp)] = 1.0
            elif inp in producer:
                K[r + i, out_index[(producer[inp], inp)]] = 1.0
        r += sys.ninputs
    rows = [out_index[(producer[s], s)] for s in cut]
    H = np.zeros((omega.size, ny, nu), dtype=complex)
    r = c = 0
    for block in systems:
        H[:, c:c + block.noutputs, r:r + block.ninputs] = frequency_response(block, omega)
        r += block.ninputs
        c += block.noutputs
    Y = np.linalg.solve(np.eye(ny) - H @ K, H @ E)
    return -Y[:, rows, :]


@dataclass(frozen=True)
class SisoMargins:
    """Classical margins of a SISO loop transfer (negative feedback).

    Attributes
    ----------
    gain_margin_db : float
        Gain margin [dB] (inf if the phase never crosses -180° on the grid).
    phase_margin_deg : float
        Smallest phase margin over the gain crossovers [deg].
    gain_crossover : float
        Frequency of that phase margin [rad/s].
    phase_crossover : float
        Frequency of the gain margin [rad/s].
    delay_margin_ms : float
        Smallest ``PM_k / ω_gc,k`` over all gain crossovers [ms].
    stability_margin : float
        Smallest distance of the Nyquist curve to -1 on the grid.
    """

    gain_margin_db: float
    phase_margin_deg: float
    gain_crossover: float
    phase_crossover: float
    delay_margin_ms: float
    stability_margin: float

    def as_dict(self) -> dict:
        return {k: float(v) for k, v in self.__dict__.items()}


def _db(g):
    g = float(g)
    return math.inf if not np.isfinite(g) else 20.0 * math.log10(g)


def _finite_or(v, default):
    v = float(v)
    return v if np.isfinite(v) else default


def siso_margins(L, omega=None) -> SisoMargins:
    """Gain, phase and delay margins of a SISO loop with :func:`control.stability_margins`.

    Parameters
    ----------
    L : ct.LTI or ndarray
        A SISO LTI system (evaluated with :func:`balanced_frequency_response`) or its
        complex frequency response on ``omega``.
    omega : array_like, optional
        Frequencies [rad/s]; default :data:`DEFAULT_OMEGA`.

    Notes
    -----
    The delay margin is ``min_k PM_k(rad) / ω_gc,k`` over all gain crossovers
    (``returnall=True``): a delay τ turns the phase by ``-ωτ``.
    """
    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    if isinstance(L, ct.LTI):
        if not L.issiso():
            raise ValueError(f"siso_margins needs a SISO loop; got {L.noutputs}×{L.ninputs}")
        resp = balanced_frequency_response(L, omega)[:, 0, 0]
    else:
        resp = np.asarray(L, dtype=complex).reshape(-1)
        if resp.shape != omega.shape:
            raise ValueError(f"frequency response has {resp.size} points; omega has "
                             f"{omega.size}")
    F = ct.frd(resp, omega)
    gms, pms, sms, wpcs, wgcs, _ = (np.atleast_1d(np.asarray(v, dtype=float)) for v in
                                    ct.stability_margins(F, returnall=True))
    # The minimum margins, as ct.stability_margins(returnall=False) picks them.
    gm, wpc = (math.inf, math.nan)
    if gms.size:
        k = int(np.argmin(np.abs(np.log(gms))))
        gm, wpc = gms[k], wpcs[k]
    pm, wgc = (math.inf, math.nan)
    if pms.size:
        k = int(np.argmin(np.abs(pms)))
        pm, wgc = pms[k], wgcs[k]
    sm = float(np.min(sms)) if sms.size else float(np.min(np.abs(1.0 + resp)))
    dm = math.inf
    for p_k, w_k in zip(pms, wgcs):
        if w_k > 0 and np.isfinite(p_k):
            dm = min(dm, math.radians(float(p_k) % 360.0) / float(w_k))
    return SisoMargins(_db(gm), _finite_or(pm, math.inf), _finite_or(wgc, math.nan),
                       _finite_or(wpc, math.nan), 1e3 * dm, sm)


def loop_at_a_time(blocks: dict, signals, consumers=None, omega=None, **kw) -> dict:
    """Loop-at-a-time margins: cut one channel of ``signals`` while the others stay
    closed, from :func:`balanced_loop_response`. Returns ``{signal: SisoMargins}``; ``kw``
    as :func:`loop_transfer`."""
    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    return {s: siso_margins(balanced_loop_response(blocks, [s], consumers, omega, **kw)
                            [:, 0, 0], omega)
            for s in signals}


def disk_margin(L, omega=None, skew: float = 0.0) -> dict:
    """Disk margin of a SISO or MIMO loop, as :func:`control.disk_margins` computes it
    (balanced sensitivity ``S + (skew - 1)/2·I``, slycot's ab13md μ upper bound for a
    MIMO loop), from the frequency response. For a MIMO loop μ is evaluated on about 300
    points of ``omega`` and then on every point near the worst of them.

    Parameters
    ----------
    L : ct.LTI or ndarray (len(omega), m, m)
        An LTI system (evaluated with :func:`balanced_frequency_response`) or its
        frequency response on ``omega``.
    omega : array_like, optional
    skew : float
        0: balanced (symmetric gain margin), 1: S, -1: T.

    Returns
    -------
    dict
        ``alpha`` (smallest disk size), ``gain_margin_db`` (disk-based, the larger
        of the two directions' limit in dB as ct reports it), ``phase_margin_deg``,
        ``omega`` [rad/s] of the worst frequency.
    """
    omega = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    resp = (balanced_frequency_response(L, omega) if isinstance(L, ct.LTI)
            else np.asarray(L))
    if resp.ndim == 1:
        resp = resp[:, None, None]
    m = resp.shape[1]
    if resp.shape[1:] != (m, m):
        raise ValueError(f"loop must be square; got {resp.shape[1:]}")
    eye = np.eye(m)
    ST = np.linalg.inv(eye + resp) + 0.5 * (skew - 1.0) * eye
    if m == 1:
        alpha = 1.0 / np.abs(ST[:, 0, 0])
    else:
        # μ (ab13md) is costly: a coarse pass (~300 points), then every point of the grid
        # within two coarse steps of the coarse minimum.
        from slycot import ab13md

        def mu_alpha(k):
            return 1.0 / ab13md(np.asfortranarray(ST[k]), np.ones(m, dtype=int),
                                2 * np.ones(m, dtype=int))[0]

        alpha = np.full(omega.size, np.inf)
        step = max(1, omega.size // 300)
        coarse = np.arange(0, omega.size, step)
        alpha[coarse] = [mu_alpha(k) for k in coarse]
        k0 = int(coarse[np.argmin(alpha[coarse])])
        for k in range(max(0, k0 - 2 * step), min(omega.size, k0 + 2 * step + 1)):
            if not np.isfinite(alpha[k]):
                alpha[k] = mu_alpha(k)
    k = int(np.argmin(alpha))
    a = alpha[k]
    g_min = (1 - 0.5 * a * (1 - skew)) / (1 + 0.5 * a * (1 + skew))
    g_max = (1 + 0.5 * a * (1 - skew)) / (1 - 0.5 * a * (1 + skew))
    if g_max <= 0:
        gm_db, pm_deg = math.inf, 90.0
    else:
        gm_db = 20 * math.log10(min(1 / g_min, g_max)) if g_min > 0 else math.inf
        c = (1 + g_min * g_max) / (g_min + g_max)
        pm_deg = math.degrees(math.acos(c)) if abs(c) < 1 else math.inf
    return {"alpha": float(a), "gain_margin_db": float(gm_db),
            "phase_margin_deg": float(pm_deg), "omega": float(omega[k])}


def closed_loop_is_stable(L: ct.StateSpace) -> bool:
    """Whether ``u = -y`` around the state-space ``L`` is stable (eigenvalues)."""
    n = L.ninputs
    cl = ct.feedback(ct.ss(L), np.eye(n), sign=-1)
    return bool(np.all(np.linalg.eigvals(cl.A).real < 0))


def mimo_delay_margin(blocks: dict, signals, consumers=None, *, tmax: float = 0.2,
                      pade_order: int = 5, tol: float = 1e-5) -> float:
    """Largest equal delay [ms] in all channels of ``signals`` that keeps the loop stable:
    a scan then bisection on a Padé (``pade_order``) delay inserted at the cut,
    judged by closed-loop eigenvalues.

    Returns inf if stable up to ``tmax`` [s], nan if unstable without delay.
    """
    L = loop_transfer(blocks, signals, consumers)
    n = L.ninputs
    if not closed_loop_is_stable(L):
        return math.nan
    Ls = ct.ss(L.A, L.B, L.C, L.D)

    def stable(tau):
        D = delay_block([f"c{i}" for i in range(n)], tau, pade_order)
        return closed_loop_is_stable(Ls * ct.ss(D.A, D.B, D.C, D.D))

    return _first_unstable_delay_ms(stable, tmax, tol, n_scan=30)


def _first_unstable_delay_ms(stable, tmax: float, tol: float, n_scan: int) -> float:
    """Largest delay [ms] before ``stable(tau)`` first turns False: a geometric scan from
    0.1 ms to ``tmax`` [s] first (stability need not be monotone in the delay), then
    bisection of the first stable -> unstable step to ``tol`` [s]; inf if never unstable."""
    prev = 0.0
    for tau in np.geomspace(1e-4, tmax, n_scan):
        if not stable(tau):
            break
        prev = tau
    else:
        return math.inf
    lo, hi = prev, tau
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return 1e3 * lo


def camera_latency_margin(blocks: dict, *, tmax: float = 0.1, pade_order: int = 3,
                          tol: float = 1e-5) -> float:
    """Largest camera latency [ms] (delay on ``x, y, Z`` into the controller, Padé of
    ``pade_order``) for which the closed loop stays stable: scan then bisection on the
    closed-loop eigenvalues. inf if stable up to ``tmax`` [s], nan if unstable at 0."""

    def stable(tau):
        return closed_loop_is_stable(loop_transfer(blocks, ["u1", "u2"], latency=tau,
                                                   pade_order=pade_order))

    if not stable(0.0):
        return math.nan
    return _first_unstable_delay_ms(stable, tmax, tol, n_scan=25)
