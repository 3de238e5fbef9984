"""Linear analyses: the ESO on its own (eq. 25) and the closed-loop linearization."""
import dataclasses
import math

import control as ct
import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.analysis import eso_poles as ep
from ibvt_ctrl.analysis import linear as lin
from ibvt_ctrl.blocks import make_robot_eso


# --------------------------------------------------------------------------- the ESO
@pytest.mark.parametrize("rho", [10.0, 45.0, 180.0])
def test_linearized_eso_block_matches_analytic_error_matrix(p, rho):
    # Eq. 25 in plant coordinates (make_robot_eso): ŵ̇ = f(ϖ, τ) + ε̂ - 2ρ(ŵ - ϖ),
    # ε̂̇ = -ρ²(ŵ - ϖ). At ϖ = 0 the Coriolis term has zero Jacobian, so the observer's
    # own A must be exactly the error matrix [[-2ρ, 1], [-ρ², 0]] per channel.
    eso = make_robot_eso(p.robot, rho)
    L = ct.linearize(eso, np.zeros(4), np.zeros(4), eps=1e-6)
    A_ref = np.kron(ep.error_matrix(rho), np.eye(2))  # states (ŵ1, ŵ2, ε̂1, ε̂2)
    # Tolerance: forward differences of a function that is linear in the ESO states:
    # only rounding, relative 1e-8 of ρ².
    np.testing.assert_allclose(L.A, A_ref, atol=1e-8 * rho**2)
    # Inputs (w1, w2, tau1, tau2): 2ρ, ρ² on the measured ϖ; M̄⁻¹ on τ (eq. 8).
    np.testing.assert_allclose(L.B[:2, :2], 2 * rho * np.eye(2), atol=1e-6 * rho)
    np.testing.assert_allclose(L.B[2:, :2], rho**2 * np.eye(2), atol=1e-6 * rho**2)
    np.testing.assert_allclose(L.B[:2, 2:], p.robot.B_matrix, rtol=1e-6)
    ev = np.sort(np.linalg.eigvals(L.A).real)
    # A double pole is sensitive: eigenvalue error ~ sqrt(matrix error) -> 1e-4 relative.
    np.testing.assert_allclose(ev, -rho * np.ones(4), rtol=1e-4)


def test_eso_discrete_poles():
    # Forward Euler of the error matrix: I + Ts·A has the double eigenvalue 1 - ρTs;
    # ZOH-exact: e^{-ρTs} (DiscreteESO docstring, eq. 25 discretized).
    for form, ref in (("euler", 1 - 45 * 0.01), ("zoh", math.exp(-0.45)),
                      ("current", math.exp(-0.45))):
        z = ep.discrete_poles(45.0, 0.01, form)
        np.testing.assert_allclose(np.real(z), [ref, ref], atol=1e-6)
    assert abs(ep.discrete_poles(180.0, 0.012, "euler")[0]) > 1.0   # ρTs = 2.16 > 2
    lim = ep.euler_limits(45.0)
    assert lim["stable"]["Ts_ms"] == pytest.approx(2e3 / 45)
    assert lim["monotone"]["Ts_ms"] == pytest.approx(1e3 / 45)
    # ζ of z = -a with ln a = -π/√3 is exactly 0.5 (definition of the limit).
    x = lim["damping_0.5"]["rho_Ts"]
    assert ep.equivalent_damping(1 - x) == pytest.approx(0.5, abs=1e-12)


def test_eso_transfer_functions_dc_and_peak():
    rho = 45.0
    hd, hn = ep.disturbance_tf(rho), ep.noise_tf(rho)
    assert abs(complex(hd(0j))) == pytest.approx(1.0)          # unit DC gain
    assert abs(complex(hn(1j * rho))) == pytest.approx(rho / 2)  # band-pass peak ρ/2 at ω = ρ


def test_noise_variance_grows_as_rho_cubed():
    # H2 norm² of ρ²s/(s+ρ)²: (1/2π)∫ρ⁴ω²/(ω²+ρ²)² dω = ρ³/4 (standard integral π/(2ρ)).
    for rho in (10.0, 45.0, 180.0):
        v = ep.noise_variance(rho, intensity=2.0)
        assert v["analytic"] == pytest.approx(2.0 * rho**3 / 4)
        assert v["lyapunov"] == pytest.approx(v["analytic"], rel=1e-9)


def test_simulated_noise_variance_matches_analytic():
    # Seeded; 50 s at ρ = 45 gives ~1000 correlation times, so the sample variance has a
    # relative standard error of about 4 %: 15 % is ~3.5 sigma.
    s = ep.simulated_noise_variance(45.0, duration=50.0, seed=3)
    assert s["ratio"] == pytest.approx(1.0, abs=0.15)
    again = ep.simulated_noise_variance(45.0, duration=50.0, seed=3)
    assert again["simulated"] == s["simulated"]


def test_ramp_tracking_error():
    # Final-value theorem: x̃2 → 2a/ρ for x2 = a t (module docstring).
    for rho in (10.0, 90.0):
        assert ep.simulated_ramp_error(rho, 3.0) == pytest.approx(6.0 / rho, rel=1e-5)


def test_eso_rejects_bad_rho():
    with pytest.raises(ValueError, match="rho = -1.0 must be finite and > 0"):
        ep.error_matrix(-1.0)


# --------------------------------------------------------------------------- closed loop
@pytest.fixture(scope="module")
def op():
    return lin.operating_point()


def test_operating_point_is_an_equilibrium(op):
    assert op.residual == 0.0
    np.testing.assert_allclose(op.delta_hat, [0.5, 3.6])   # bound of the paper's θ
    with pytest.raises(ValueError, match="not an equilibrium"):
        lin.linearize_closed_loop(dataclasses.replace(op, residual=1e-3))


def test_closed_loop_is_stable_and_slowest_pole_is_lambda_min(op):
    poles = lin.closed_loop_poles(op)
    assert len(poles) == 18                     # 6 plant + 14 controller - 2 frozen δ̂
    assert np.all(poles.real < 0)
    # The slowest pole is the e1 decay at λmin(Γ) = 4 /s with the paper's gains (ζ/2 of
    # eq. 46). 1 %: the coupling through J e2 and the filters shifts it by ~0.1 %.
    assert lin.slowest_pole(poles).real == pytest.approx(-4.0, rel=0.01)
    assert lin.lyapunov_rate(ib.paper_parameters().gains) == 8.0     # ζ = 2λmin(Γ)
    assert lin.linearization_accuracy(op) < 1e-3


def test_blocks_reassemble_the_closed_loop(op):
    b = lin.linear_blocks()
    assert b["residual"] == 0.0
    systems = [b[k] for k in ("camera", "robot", "motor", "controller")]
    cl = ct.interconnect(systems, inplist=["x_d"], outlist=["u1"], check_unused=False)
    a = np.sort_complex(np.linalg.eigvals(cl.A))
    ref = np.sort_complex(lin.closed_loop_poles(op))
    # Same Jacobians up to the finite-difference step (about 1e-5 relative, see module).
    np.testing.assert_allclose(a, ref, rtol=1e-3, atol=1e-3)


def test_frozen_controller_refuses_exact_sgn_and_sampled(p):
    g0 = p.replace(gains=dataclasses.replace(p.gains, sgn_boundary_layer=0.0))
    with pytest.raises(ValueError, match="not differentiable"):
        lin.frozen_delta_controller("adaptive-eso", g0)
    with pytest.raises(ValueError, match="continuous controller"):
        lin.frozen_delta_controller("adaptive-eso", p, options=ib.ControllerOptions(period=0.01))
    with pytest.raises(ValueError, match="delta_hat"):
        lin.frozen_delta_controller("adaptive-eso", p, delta_hat=(-1.0, 0.0))


def test_studies_are_registered_and_eso_poles_writes_its_folder(tmp_path):
    import json

    from ibvt_ctrl.report import STUDIES, write_reports

    assert {"eso-poles", "margins", "mismatch", "actuator-limits", "lyapunov"} <= set(STUDIES)
    write_reports(tmp_path, ["eso-poles"], quick=True)
    folder = tmp_path / "eso-poles"
    assert (folder / "report.md").read_text().startswith("# ESO poles")
    m = json.loads((folder / "metrics.json").read_text())
    # The noise simulation in the report must agree with ρ³/4 (see the test above).
    assert all(abs(r["sim_ratio"] - 1) < 0.15 for r in m["noise"])
    assert {p.name for p in folder.glob("*.png")} == {"discrete_poles.png", "bode.png",
                                                      "noise_and_ramp.png"}


def test_find_operating_point_agrees_with_the_constructed_one(op):
    # Seed 0 as in the margins study. scipy's fsolve on these badly scaled SI states is not
    # robust (other seeds stop at residuals of 1e-5 ... 1e-3 or fail), so this is a
    # cross-check of the constructed point, not a solver test.
    r = lin.solve_operating_point(op, rel=0.05, seed=0)
    assert r["success"]
    assert r["distance"] < 1e-6 and r["residual"] < 1e-6
