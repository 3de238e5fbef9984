"""Margins: a textbook loop with known values, then the linearized closed loop."""
import math

import control as ct
import numpy as np
import pytest

from ibvt_ctrl.analysis import linear as lin
from ibvt_ctrl.analysis import margins as mg

# L(s) = 1/(s(s+1)(s+2)): phase -180° at ω = √2 where |L| = 1/6, so GM = 6 = 15.563 dB
# (e.g. Franklin, Powell & Emami-Naeini, Feedback Control of Dynamic Systems, root-locus /
# Bode examples; Routh: K_crit = 6). Gain crossover ω_gc = 0.4457 rad/s (root of
# ω²(ω²+1)(ω²+4) = 1), PM = 180° - 90° - atan(ω) - atan(ω/2) = 53.41°.
TEXTBOOK = ct.tf([1.0], [1.0, 3.0, 2.0, 0.0])
W_GC = 0.445747959632


def test_textbook_margins():
    m = mg.siso_margins(TEXTBOOK)
    # Tolerances: margins from ct.frd data on a 3000-point grid are interpolated (spline);
    # 1e-4 relative is well inside what that gives and still catches a wrong formula.
    assert m.gain_margin_db == pytest.approx(20 * math.log10(6.0), rel=1e-4)
    assert m.phase_crossover == pytest.approx(math.sqrt(2.0), rel=1e-4)
    assert m.gain_crossover == pytest.approx(W_GC, rel=1e-4)
    pm = 180 - 90 - math.degrees(math.atan(W_GC)) - math.degrees(math.atan(W_GC / 2))
    assert m.phase_margin_deg == pytest.approx(pm, rel=1e-4)
    assert m.delay_margin_ms == pytest.approx(1e3 * math.radians(pm) / W_GC, rel=1e-4)


def test_textbook_disk_margin_matches_python_control_and_mimo_diagonal():
    d = mg.disk_margin(TEXTBOOK)
    ref = ct.disk_margins(TEXTBOOK, mg.DEFAULT_OMEGA)
    assert d["alpha"] == pytest.approx(float(ref[0]), rel=1e-9)
    assert d["gain_margin_db"] == pytest.approx(float(ref[1]), rel=1e-9)
    assert d["phase_margin_deg"] == pytest.approx(float(ref[2]), rel=1e-9)
    # Two identical decoupled loops: the μ bound of a diagonal matrix is its largest
    # entry, so the MIMO disk margin equals the SISO one (grid refinement: rel 1e-3).
    L2 = ct.append(ct.ss(TEXTBOOK), ct.ss(TEXTBOOK))
    d2 = mg.disk_margin(L2)
    assert d2["alpha"] == pytest.approx(d["alpha"], rel=1e-3)


def test_delay_block():
    D = mg.delay_block(["a"], 0.01, order=3)
    # Padé: all-pass, phase -ωτ at low frequency.
    r = complex(mg.frequency_response(D, [10.0])[0, 0, 0])
    assert abs(r) == pytest.approx(1.0, rel=1e-9)
    assert np.angle(r) == pytest.approx(-0.1, rel=1e-6)
    with pytest.raises(ValueError, match="latency = -0.001 must be finite and >= 0"):
        mg.delay_block(["a"], -0.001)


@pytest.fixture(scope="module")
def blocks():
    return lin.linear_blocks()


def test_loop_transfer_sign_convention(blocks):
    # Closing u_in = u (negative feedback around L = -G) must give back the closed loop.
    L = mg.loop_transfer(blocks, ["u1", "u2"])
    cl = ct.feedback(L, np.eye(2), sign=-1)
    ev = np.sort_complex(np.linalg.eigvals(cl.A))
    ref = np.sort_complex(lin.closed_loop_poles(lin.operating_point()))
    # Compare the 18 closed-loop poles (the cut adds none). Finite-difference level.
    np.testing.assert_allclose(ev, ref, rtol=1e-3, atol=1e-3)
    with pytest.raises(ValueError, match="cut signal 'v1' is not an output"):
        mg.loop_transfer(blocks, ["v1"])


def test_frequency_response_composition_matches_state_space(blocks):
    # Away from the double integrator the state-space loop is well conditioned: the
    # composed response must agree with it there.
    w = np.array([20.0, 70.0, 300.0])
    comp = mg.loop_frequency_response(blocks, ["u1"], omega=w)[:, 0, 0]
    ss = mg.frequency_response(mg.loop_transfer(blocks, ["u1"]), w)[:, 0, 0]
    np.testing.assert_allclose(comp, ss, rtol=1e-6)


def test_gain_margin_of_closed_loop_is_where_it_goes_unstable(blocks):
    m = mg.loop_at_a_time(blocks, ["u1"])["u1"]
    k = 10 ** (m.gain_margin_db / 20)
    L = mg.loop_transfer(blocks, ["u1"])
    # 2 % either side of the margin: stable inside, unstable outside.
    assert mg.closed_loop_is_stable(0.98 * k * L)
    assert not mg.closed_loop_is_stable(1.02 * k * L)


def test_closed_loop_disk_margin_is_finite_and_positive(blocks):
    Lu = mg.loop_frequency_response(blocks, ["u1", "u2"])
    d = mg.disk_margin(Lu)
    assert 0.0 < d["alpha"] < 2.0
    assert 0.0 < d["gain_margin_db"] < math.inf
    assert 0.0 < d["phase_margin_deg"] < 90.0
    ref = ct.disk_margins(mg.loop_transfer(blocks, ["u1", "u2"]), mg.DEFAULT_OMEGA)
    assert d["alpha"] == pytest.approx(float(ref[0]), rel=1e-3)


def test_mimo_delay_margin_brackets_stability(blocks):
    dm = mg.mimo_delay_margin(blocks, ["u1", "u2"])
    assert 0.0 < dm < 50.0
    L = mg.loop_transfer(blocks, ["u1", "u2"])
    for tau, stable in ((0.9 * dm * 1e-3, True), (1.1 * dm * 1e-3, False)):
        D = mg.delay_block(["a", "b"], tau, 5)
        assert mg.closed_loop_is_stable(ct.ss(L.A, L.B, L.C, L.D) * ct.ss(D.A, D.B, D.C, D.D)) is stable
