"""Check of the Lyapunov bound of Theorem 1 along a simulated run (eqs. 42–47).

Eq. 46: V̇ ≤ -ζV + μ with ζ = 2 λmin(Γ) and μ = β λmin(Γ) + σ(ξ12² + ξ22²), hence
(eq. 47) for t ≥ T_m

    V(t) ≤ e^{-ζ(t - T_m)} V(T_m) + (μ/ζ)(1 - e^{-ζ(t - T_m)}).

The paper gives Γ and σ but not ξ12, ξ22 (the ESO error bounds of Lemmas 1–2 after T_m),
β = δ̃ᵀWδ̃ (which changes with δ̂) nor T_m. Choices made here, stated in the report:

* ξ12 = max_{t ≥ T_m} ‖ε(t) - ε̂(t)‖ and ξ22 = max_{t ≥ T_m} ‖d(t) - d̂(t)‖, measured on the
  run (the ESO estimates ε and d; in the error coordinates its extended state also holds
  the error of the derivative estimate of ϖ̇_d, so this is the natural reading);
* β = max_{t ≥ T_m} δ̃ᵀWδ̃ with δ = the bound of θ of the scenario (as V of eq. 42 uses);
* T_m scanned over a grid; the bound "holds from T_m" if V ≤ bound at every sample
  t ≥ T_m.
"""
from __future__ import annotations

import numpy as np

__all__ = ["lyapunov_constants", "lyapunov_bound", "check_lyapunov_bound"]


def _lam_min(gains) -> float:
    return min(float(np.linalg.eigvalsh(gains.matrix(n)).min())
               for n in ("Gamma1", "Gamma2", "Gamma3"))


def lyapunov_constants(res, T_m: float) -> dict:
    """ζ, μ and their ingredients for the run ``res`` (a SimulationResult of the
    adaptive controller) from ``T_m`` [s] on (see the module notes)."""
    sc = res.scenario
    g = sc.controller_params.gains
    mask = res.t >= T_m - 1e-12
    if not mask.any():
        raise ValueError(f"T_m = {T_m!r} s is after the end of the run ({res.t[-1]} s)")
    lam = _lam_min(g)
    eps_err = res.stack(("eps1", "eps2")) - res.stack(("eps_hat1", "eps_hat2"))
    d_err = res.stack(("d1", "d2")) - res.stack(("d_hat1", "d_hat2"))
    xi12 = float(np.max(np.linalg.norm(eps_err[mask], axis=1)))
    xi22 = float(np.max(np.linalg.norm(d_err[mask], axis=1)))
    delta = np.asarray(sc.theta.bound(), dtype=float)
    delta_tilde = delta - res.stack(("delta_hat1", "delta_hat2"))
    W = g.matrix("W")
    beta_t = np.einsum("ki,ij,kj->k", delta_tilde, W, delta_tilde)
    beta = float(np.max(beta_t[mask]))
    mu = beta * lam + g.sigma * (xi12**2 + xi22**2)
    return {"T_m_s": float(T_m), "lambda_min": lam, "zeta": 2.0 * lam, "sigma": g.sigma,
            "xi12": xi12, "xi22": xi22, "beta": beta, "mu": mu, "mu_over_zeta": mu / (2.0 * lam)}


def lyapunov_bound(t, V_Tm: float, T_m: float, zeta: float, mu: float) -> np.ndarray:
    """Right-hand side of eq. 47 at times ``t`` ≥ ``T_m``."""
    e = np.exp(-zeta * (np.asarray(t, dtype=float) - T_m))
    return e * V_Tm + (mu / zeta) * (1.0 - e)


def check_lyapunov_bound(res, T_m_grid=(0.0, 0.5, 1.0, 2.0, 3.0, 5.0)) -> dict:
    """Whether V(t) of eq. 42 (controller output ``V``) stays below eq. 47 after each
    ``T_m`` of the grid.

    Returns
    -------
    dict
        ``rows``: per T_m the constants of :func:`lyapunov_constants`, ``holds``,
        ``first_violation_s`` (None if it holds), ``mu_needed`` (the smallest μ with which
        eq. 47 holds on the run from T_m), ``late_V_over_ultimate`` (max V over the second
        half of the window divided by μ/ζ);
        ``holds_from_s``: the smallest grid T_m from which the bound holds (None if none).
    """
    V = res["V"]
    rows = []
    for T_m in T_m_grid:
        if T_m >= res.t[-1]:
            continue
        consts = lyapunov_constants(res, T_m)
        k0 = int(np.searchsorted(res.t, T_m - 1e-12))
        t = res.t[k0:]
        bound = lyapunov_bound(t, V[k0], res.t[k0], consts["zeta"], consts["mu"])
        bad = np.nonzero(V[k0:] > bound * (1.0 + 1e-9))[0]
        # Tightness: the smallest μ for which eq. 47 would still hold on this run, and the
        # largest V/(μ/ζ) over the last half of the window (how loose the ultimate bound is).
        tau = t[1:] - t[0]
        decay = np.exp(-consts["zeta"] * tau)
        mu_needed = float(max(0.0, np.max(consts["zeta"] * (V[k0 + 1:] - decay * V[k0])
                                          / (1.0 - decay)))) if tau.size else 0.0
        late = t >= t[0] + 0.5 * (t[-1] - t[0])
        late_ratio = (float(np.max(V[k0:][late]) / consts["mu_over_zeta"])
                      if consts["mu_over_zeta"] > 0 else float("inf"))
        rows.append(consts | {"holds": bad.size == 0,
                              "first_violation_s": None if bad.size == 0 else float(t[bad[0]]),
                              "V_Tm": float(V[k0]), "mu_needed": mu_needed,
                              "late_V_over_ultimate": late_ratio})
    holds_from = next((r["T_m_s"] for r in rows if r["holds"]), None)
    return {"rows": rows, "holds_from_s": holds_from}
