"""Mismatch Monte Carlo, transient metrics and the Lyapunov-bound check."""
import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.analysis import lyapunov as ly
from ibvt_ctrl.analysis import robustness as rb
from ibvt_ctrl.sim import engines
from ibvt_ctrl.sim.result import SimulationResult


def tiny_paper():
    return ib.paper_scenario(t_final=0.3, steady_state_from=0.15)


def test_perturbation_is_seeded_bounded_and_symmetric(p):
    a, fa = rb.perturb_parameters(p, np.random.default_rng(7), 0.3)
    b, fb = rb.perturb_parameters(p, np.random.default_rng(7), 0.3)
    c, fc = rb.perturb_parameters(p, np.random.default_rng(8), 0.3)
    assert a == b and fa == fb
    assert fa != fc
    assert all(0.7 <= f <= 1.3 for f in fa.values())
    M = a.robot.M_matrix
    assert M[0, 1] == M[1, 0]
    assert np.linalg.eigvalsh(M).min() > 0
    assert a.gains == p.gains                         # the design is not perturbed
    assert a.camera.height == pytest.approx(p.camera.height * fa["h"])
    assert a.motor.K2[1] == pytest.approx(p.motor.K2[1] * fa["K2_2"])
    with pytest.raises(ValueError, match=r"level = 1.5 must be in \(0, 1\)"):
        rb.perturb_parameters(p, np.random.default_rng(0), 1.5)


def test_monte_carlo_is_reproducible_and_keeps_the_nominal_model():
    seen = []

    def recording(scenario, controller, options, **kw):
        seen.append(scenario)
        return engines.ENGINES["sampled"](scenario, controller, options, **kw)

    engines.register_engine("test-recording", recording)
    try:
        base = tiny_paper()
        r1 = rb.monte_carlo(0.1, 2, seed=11, base=base, controllers=("adaptive-eso",),
                            engine="test-recording")
        r2 = rb.monte_carlo(0.1, 2, seed=11, base=base, controllers=("adaptive-eso",),
                            engine="sampled")
    finally:
        del engines.ENGINES["test-recording"]
    assert [r["factors"] for r in r1] == [r["factors"] for r in r2]
    assert [r["summary"].max_error_px for r in r1] == [r["summary"].max_error_px for r in r2]
    # The engine got the perturbed plant as params and the nominal one as the model.
    assert len(seen) == 2
    for sc in seen:
        assert sc.model_params == base.params
        assert sc.params != base.params
        assert sc.controller_params == base.params
    s = rb.monte_carlo_summary(r1, threshold_px=1e6)
    assert s["adaptive-eso"]["runs"] == 2
    assert s["adaptive-eso"]["completed_rate"] == 1.0
    with pytest.raises(ValueError, match="n = 0 must be >= 1"):
        rb.monte_carlo(0.1, 0, base=base)


def _synthetic(e_px, V=None, dt=0.01):
    """A SimulationResult of the paper scenario with a prescribed image error [px]."""
    sc = ib.paper_scenario(t_final=dt * (len(e_px) - 1))
    cam = sc.params.camera
    e_px = np.asarray(e_px, dtype=float)
    s = cam.from_px(e_px + np.asarray(sc.sd_px))
    n = len(e_px)
    t = np.arange(n) * dt
    z = np.zeros(n)
    sig = {"x": s[:, 0], "y": s[:, 1]}
    for name in ("u1", "u2", "u_cmd1", "u_cmd2", "d_hat1", "d_hat2", "d1", "d2", "eps1", "eps2",
                 "eps_hat1", "eps_hat2"):
        sig[name] = z
    sig["delta_hat1"], sig["delta_hat2"] = np.full(n, 0.5), np.full(n, 3.6)   # δ̃ = 0
    sig["V"] = z if V is None else np.asarray(V, dtype=float)
    return SimulationResult(t=t, signals=sig, scenario=sc, controller="adaptive-eso",
                            engine="synthetic")


def test_transient_metrics_on_a_known_error():
    # e_x from -200 px rising linearly to +50 px at t = 2.5 s then 0: overshoot 50 px,
    # ‖e1‖ ≤ 20 px from the first sample after the ramp.
    n = 401
    ex = np.where(np.arange(n) <= 250, np.linspace(-200, 50, 251).tolist() + [0] * (n - 251), 0.0)
    e = np.stack([ex, np.zeros(n)], axis=1)
    m = rb.transient_metrics(_synthetic(e), band_px=20.0)
    assert m["overshoot_x_px"] == pytest.approx(50.0)
    assert m["peak_error_px"] == pytest.approx(200.0)
    assert m["settling_time_s"] == pytest.approx(2.51)
    assert m["saturated_fraction"] == 0.0


def test_lyapunov_bound_formula_and_check():
    zeta, mu, V0 = 8.0, 0.4, 2.0
    t = np.linspace(0, 5, 501)
    B = ly.lyapunov_bound(t, V0, 0.0, zeta, mu)
    assert B[0] == pytest.approx(V0)
    assert B[-1] == pytest.approx(mu / zeta, rel=1e-12)
    # With zero ESO errors and δ̃ = 0, μ = 0 (eq. 46): V = V0 e^{-ζt} meets eq. 47 with
    # equality, V decaying slower than ζ violates it.
    e = np.zeros((501, 2))
    ok = ly.check_lyapunov_bound(_synthetic(e, V=V0 * np.exp(-8.0 * t)), (0.0,))
    assert ok["rows"][0]["mu"] == 0.0 and ok["rows"][0]["zeta"] == 8.0
    assert ok["rows"][0]["holds"] and ok["holds_from_s"] == 0.0
    bad = ly.check_lyapunov_bound(_synthetic(e, V=V0 * np.exp(-4.0 * t)), (0.0,))
    assert not bad["rows"][0]["holds"]
    assert bad["rows"][0]["first_violation_s"] == pytest.approx(0.01)
    assert bad["holds_from_s"] is None
    with pytest.raises(ValueError, match="after the end of the run"):
        ly.lyapunov_constants(_synthetic(e, V=np.ones(501)), 10.0)


def test_lyapunov_study_writes_its_folder(tmp_path):
    import json

    from ibvt_ctrl.report import write_reports

    write_reports(tmp_path, ["lyapunov"], quick=True)
    m = json.loads((tmp_path / "lyapunov" / "metrics.json").read_text())
    assert m["rows"][0]["zeta"] == 8.0                  # 2 λmin(diag(4, 4)), eq. 46
    assert (tmp_path / "lyapunov" / "lyapunov.png").exists()
