"""The linear ESO of eqs. 25 / 34 on its own: poles, discretizations, transfer functions,
noise and ramp errors.

Per channel the ESO observes ``ẋ1 = F + x2``, ``ẋ2 = h(t)`` from ``y = x1 + n``:

    x̂2 = ρ²/(s+ρ)² · x2 + ρ²s/(s+ρ)² · n                                  (from eq. 25)

so the estimation error has the double pole -ρ (error matrix ``[[-2ρ, 1], [-ρ², 0]]``),
a disturbance reaches its estimate through ``ρ²/(s+ρ)²`` and white measurement noise of
intensity q [unit²·s] gives ``var(x̂2) = q ρ³ / 4`` (the H2 norm² of ``ρ²s/(s+ρ)²``).
A ramp ``x2 = a t`` is tracked with the steady error ``2a/ρ`` (final-value theorem on
``1 - ρ²/(s+ρ)² = s(s+2ρ)/(s+ρ)²``).
"""
from __future__ import annotations

import math

import control as ct
import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import solve_continuous_lyapunov, solve_discrete_lyapunov
from scipy.signal import lfilter, ss2tf

from ..laws.eso import DiscreteESO, eso_rhs

__all__ = [
    "error_matrix",
    "continuous_poles",
    "discrete_poles",
    "equivalent_damping",
    "euler_limits",
    "disturbance_tf",
    "noise_tf",
    "noise_variance",
    "simulated_noise_variance",
    "discrete_noise_variance",
    "ramp_error",
    "simulated_ramp_error",
]


def _rho(rho) -> float:
    r = float(rho)
    if not (math.isfinite(r) and r > 0):
        raise ValueError(f"rho = {rho!r} must be finite and > 0 [rad/s]")
    return r


def error_matrix(rho: float) -> np.ndarray:
    """A of the estimation error ``(x̃1, x̃2)``: ``[[-2ρ, 1], [-ρ², 0]]`` (eq. 25)."""
    r = _rho(rho)
    return np.array([[-2.0 * r, 1.0], [-(r**2), 0.0]])


def continuous_poles(rho: float) -> np.ndarray:
    """Eigenvalues of :func:`error_matrix`: the double pole -ρ [1/s]."""
    return np.linalg.eigvals(error_matrix(rho))


def discrete_poles(rho: float, period: float, form: str) -> np.ndarray:
    """Error poles of the ESO discretized at ``period`` [s] in ``form``
    (``"euler"``: 1 - ρTs double; ``"zoh"``, ``"current"``: e^{-ρTs} double), from
    :class:`~ibvt_ctrl.laws.eso.DiscreteESO`."""
    return DiscreteESO(_rho(rho), period, form).poles


def equivalent_damping(z) -> float:
    """Damping ratio of the continuous pole ``s = ln(z)/Ts`` equivalent to a discrete
    pole ``z`` (principal branch; a negative real ``z`` maps to a pole at the Nyquist
    frequency). 1 for ``0 < z < 1``, 0 on the unit circle, negative outside."""
    z = complex(z)
    if z == 0:
        return 1.0
    s = np.log(z)
    return float(-s.real / abs(s))


def euler_limits(rho: float) -> dict:
    """Limits of the forward-Euler ESO in ρTs and in Ts [s] for this ρ.

    Returns
    -------
    dict
        ``monotone`` (ρTs ≤ 1: poles in [0, 1), no sign-alternating ringing),
        ``damping_0.5`` (the equivalent damping of the double pole 1 - ρTs drops below
        0.5 beyond this ρTs), ``stable`` (ρTs < 2: poles inside the unit circle); each as
        ``{"rho_Ts": .., "Ts_ms": ..}``.
    """
    r = _rho(rho)
    # 1 - x = -a with ζ(-a) = 0.5: -ln a / sqrt(ln²a + π²) = 0.5 -> ln a = -π/√3.
    x_half = 1.0 + math.exp(-math.pi / math.sqrt(3.0))
    return {k: {"rho_Ts": v, "Ts_ms": 1e3 * v / r}
            for k, v in (("monotone", 1.0), ("damping_0.5", x_half), ("stable", 2.0))}


def disturbance_tf(rho: float) -> ct.TransferFunction:
    """Disturbance → estimate, ``x̂2/x2 = ρ²/(s+ρ)²``."""
    r = _rho(rho)
    return ct.tf([r**2], [1.0, 2.0 * r, r**2])


def noise_tf(rho: float) -> ct.TransferFunction:
    """Measurement noise → estimate, ``x̂2/n = ρ²s/(s+ρ)²`` [1/s]."""
    r = _rho(rho)
    return ct.tf([r**2, 0.0], [1.0, 2.0 * r, r**2])


def noise_variance(rho: float, intensity: float = 1.0) -> dict:
    """Stationary variance of x̂2 for white measurement noise of two-sided intensity
    ``intensity`` [unit²·s]: analytic ``q ρ³/4`` and from the Lyapunov equation of a
    realization of :func:`noise_tf` (the two must agree)."""
    r = _rho(rho)
    sys = ct.ss(noise_tf(r))
    P = solve_continuous_lyapunov(sys.A, -intensity * sys.B @ sys.B.T)
    return {"analytic": intensity * r**3 / 4.0, "lyapunov": float((sys.C @ P @ sys.C.T)[0, 0])}


def _zoh_filter(rho: float, h: float):
    """lfilter coefficients of the ZOH-exact ESO (``DiscreteESO(form="zoh")``) from the
    held measurement y to x̂2 at step h."""
    eso = DiscreteESO(rho, h, "zoh")
    Bd = eso.Bd[:, 1:2]                  # column of the measurement y (F = 0)
    C = np.array([[0.0, 1.0]])
    num, den = ss2tf(eso.Ad, Bd, C, np.zeros((1, 1)))
    return np.atleast_1d(np.squeeze(num)), den


def simulated_noise_variance(rho: float, *, sigma_n: float = 1e-3, step: float = 2e-4,
                             duration: float = 200.0, seed: int = 0) -> dict:
    """Variance of x̂2 from a simulation: the ZOH-exact ESO (:class:`DiscreteESO`,
    form ``"zoh"``) at ``step`` [s] fed with white measurement noise of standard
    deviation ``sigma_n`` held over each step (intensity ``q = σn²·step``), F = x2 = 0.

    Returns
    -------
    dict
        ``simulated``, ``analytic`` (``qρ³/4``), ``ratio``, ``intensity``.
    """
    r = _rho(rho)
    rng = np.random.default_rng(seed)
    n = int(round(duration / step))
    noise = sigma_n * rng.standard_normal(n)
    num, den = _zoh_filter(r, step)
    est = lfilter(num, den, noise)
    est = est[int(10.0 / (r * step)):]          # drop ~10 time constants of transient
    q = sigma_n**2 * step
    sim = float(np.var(est))
    ana = q * r**3 / 4.0
    return {"simulated": sim, "analytic": ana, "ratio": sim / ana, "intensity": q}


def discrete_noise_variance(rho: float, period: float, form: str = "current",
                            sigma_n: float = 1.0) -> float:
    """Exact stationary variance of the disturbance estimate of a sampled ESO fed with
    white measurement noise of variance ``sigma_n²`` per sample (discrete Lyapunov).

    For the ``"current"`` form the estimate is the corrected x̂2 used by the law."""
    eso = DiscreteESO(_rho(rho), period, form)
    Ts = period
    if form == "current":
        # prior x⁻(k+1) = Φ (x⁻ + K(y - H x⁻)); estimate x̂(k) = x⁻ + K(y - Hx⁻).
        Phi = np.array([[1.0, Ts], [0.0, 1.0]])
        K = np.array([[eso.l1], [eso.l2 / Ts]])
        H = np.array([[1.0, 0.0]])
        A = Phi @ (np.eye(2) - K @ H)
        B = Phi @ K
        P = solve_discrete_lyapunov(A, sigma_n**2 * B @ B.T)
        Cx = (np.eye(2) - K @ H)[1:2]
        return float((Cx @ P @ Cx.T)[0, 0] + (K[1, 0] ** 2) * sigma_n**2)
    A, B = eso.Ad, eso.Bd[:, 1:2]
    P = solve_discrete_lyapunov(A, sigma_n**2 * B @ B.T)
    return float(P[1, 1])


def ramp_error(rho: float, slope: float) -> float:
    """Steady error ``x2 - x̂2 = 2a/ρ`` of the ESO for a ramp disturbance ``x2 = a t``."""
    return 2.0 * float(slope) / _rho(rho)


def simulated_ramp_error(rho: float, slope: float, *, duration: float | None = None) -> float:
    """Final ``x2 - x̂2`` of the continuous ESO (:func:`~ibvt_ctrl.laws.eso.eso_rhs`,
    eq. 25) integrated with ``solve_ivp`` (rtol 1e-10) for ``ẋ1 = x2 = a t`` (F = 0),
    from zero initial estimates over ``duration`` (default 20/ρ) [s]."""
    r = _rho(rho)
    T = 20.0 / r if duration is None else float(duration)

    def rhs(t, z):
        x1, x1h, x2h = z
        a, b = eso_rhs(x1h, x2h, x1, 0.0, r)
        return [slope * t, a, b]

    sol = solve_ivp(rhs, (0.0, T), [0.0, 0.0, 0.0], rtol=1e-10, atol=1e-12)
    return float(slope * T - sol.y[2, -1])
