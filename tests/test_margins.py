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


# The cuts of the margins study (voltages, torques into the robot, the image channel), one
# with camera latency (Padé states in the loop).
STUDY_CUTS = [(["u1"], None, 0.0), (["u1", "u2"], None, 0.0), (["tau1"], ["robot"], 0.0),
              (["tau1", "tau2"], ["robot"], 0.0), (["x"], ["controller"], 0.0),
              (["y"], ["controller"], 0.0), (["u1", "u2"], None, 5e-3)]


def _rel_err(H, ref):
    """Largest entry error per frequency, relative to the largest entry of ``ref``."""
    return np.abs(H - ref).max(axis=(1, 2)) / np.abs(ref).max(axis=(1, 2))


@pytest.mark.parametrize("cut, consumers, latency", STUDY_CUTS)
def test_balanced_library_response_matches_block_wise_on_study_grid(blocks, cut, consumers,
                                                                    latency):
    # The margins study's grid (3000 points, 1e-2..1e4 rad/s). Measured: at most 1e-9 from
    # 0.1 rad/s up (the crossovers are at 4-90 rad/s); below 0.1 rad/s the double
    # integrator makes |L| reach 2e10 at the torques and the balanced library path's forward
    # error grows to 1e-6 at 0.01 rad/s (the block-wise response is within 7e-12 of a
    # 50-digit solve there, see test_balanced_response_against_high_precision_solve). The
    # tolerances leave a factor of 10 for other LAPACK/BLAS builds; the unbalanced path
    # (relative error ~1) fails them, and so does balancing A alone (7e12 at the two torques).
    w = mg.DEFAULT_OMEGA
    H = mg.balanced_loop_response(blocks, cut, consumers, w, latency=latency)
    ref = mg.loop_frequency_response(blocks, cut, consumers, w, latency=latency)
    err = _rel_err(H, ref)
    low = w < 0.1
    assert err[~low].max() < 1e-8, f"max {err[~low].max():.2e} at ω = {w[~low][err[~low].argmax()]:.3g}"
    assert err[low].max() < 1e-5, f"max {err[low].max():.2e} at ω = {w[low][err[low].argmax()]:.3g}"


def test_unbalanced_library_response_is_wrong_on_this_loop(blocks):
    # Documents the upstream problem (docs/analysis.md, "Numerics of the margins"):
    # ct.frequency_response of the unbalanced realization (slycot TB05AD, no balancing)
    # returns round-off at low frequency. Measured with control 0.10.2 / slycot 0.7.1:
    # relative error 1.0 at 0.01 and 1 rad/s, identical on every run. If this assertion
    # fails, python-control evaluates this loop correctly now: balancing may be unneeded.
    L = mg.loop_transfer(blocks, ["u1"])
    w = np.array([0.01, 0.1, 1.0])
    ref = mg.loop_frequency_response(blocks, ["u1"], omega=w)[:, 0, 0]
    raw = ct.frequency_response(L, w).complex
    assert np.max(np.abs(raw - ref) / np.abs(ref)) > 1e-2, (
        "ct.frequency_response of the unbalanced loop agrees with the block-wise response: "
        "the upstream problem may be fixed")
    bal = mg.balanced_frequency_response(L, w)[:, 0, 0]
    np.testing.assert_allclose(bal, ref, rtol=1e-8)


def _diagonal_scaling(sys, bal):
    """The ``t`` with ``bal = (A t/t_i, B/t_i, C t_j)``, read off the nonzero entries of
    ``A``, ``B`` and ``C`` (least squares in log2, rounded to integers)."""
    n = sys.nstates
    rows, rhs = [], []
    for (i, j) in np.argwhere(sys.A != 0):
        if i != j:
            r = np.zeros(n)
            r[j], r[i] = 1.0, -1.0
            rows.append(r)
            rhs.append(np.log2(abs(bal.A[i, j] / sys.A[i, j])))
    for (i, j) in np.argwhere(sys.B != 0):
        rows.append(-np.eye(n)[i])
        rhs.append(np.log2(abs(bal.B[i, j] / sys.B[i, j])))
    for (i, j) in np.argwhere(sys.C != 0):
        rows.append(np.eye(n)[j])
        rhs.append(np.log2(abs(bal.C[i, j] / sys.C[i, j])))
    k = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
    return 2.0 ** np.round(k)


@pytest.mark.parametrize("cut, consumers", [(["u1"], None), (["tau1", "tau2"], ["robot"])])
def test_balanced_realization_is_an_exact_similarity(blocks, cut, consumers):
    L = mg.loop_transfer(blocks, cut, consumers)
    Lb = mg.balanced_realization(L)
    assert (Lb.input_labels, Lb.output_labels, Lb.state_labels) == (
        L.input_labels, L.output_labels, L.state_labels)
    # A diagonal similarity by powers of two: bit for bit, with one scaling t for A, B, C.
    t = _diagonal_scaling(L, Lb)
    np.testing.assert_array_equal(Lb.A, L.A * t[None, :] / t[:, None])
    np.testing.assert_array_equal(Lb.B, L.B / t[:, None])
    np.testing.assert_array_equal(Lb.C, L.C * t[None, :])
    np.testing.assert_array_equal(Lb.D, L.D)
    # ... and it balances: the nonzero entries of [A B; C] span fewer decades.
    def span(s):
        v = np.abs(np.concatenate([s.A.ravel(), s.B.ravel(), s.C.ravel()]))
        v = v[v > 0]
        return np.log10(v.max() / v.min())
    assert span(Lb) < span(L) - 4.0
    # Same eigenvalues. The loop has a (near-)double eigenvalue at -45 /s, which round-off
    # splits by ~sqrt(eps)·|λ| (measured: 2e-6 between the two realizations); the other
    # eigenvalues agree to 1e-12. Tolerance 1e-7·max|λ| = 1.4e-5, each eigenvalue matched
    # to the nearest one of the other set.
    ev, evb = (np.linalg.eigvals(s.A) for s in (L, Lb))
    dist = np.abs(ev[:, None] - evb[None, :])
    tol = 1e-7 * np.abs(ev).max()
    assert dist.min(axis=1).max() < tol and dist.min(axis=0).max() < tol
    # Same transfer, evaluated independently of python-control: numpy.linalg.solve of
    # (jωI - A)x = B on the unbalanced realization (LU with partial pivoting is accurate on
    # it: within 6e-10 of a 50-digit solve at 0.01 rad/s, 2e-13 from 1 rad/s up).
    w = np.array([0.1, 1.0, 20.0, 73.3, 1e3])
    np.testing.assert_allclose(mg.balanced_frequency_response(L, w),
                               mg.frequency_response(L, w), rtol=1e-8)


def test_balanced_response_against_high_precision_solve(blocks):
    mp = pytest.importorskip("mpmath")
    mp.mp.dps = 40
    L = mg.loop_transfer(blocks, ["tau1"], ["robot"])
    A, B, C = (mp.matrix(m.tolist()) for m in (L.A, L.B, L.C))
    w = np.array([0.01, 1.0, 73.3])
    ref = []
    for x in w:
        X = mp.lu_solve(mp.mpc(0, x) * mp.eye(L.nstates) - A, B)
        ref.append(complex((C * X)[0, 0]) + L.D[0, 0])
    ref = np.array(ref)
    # Measured: balanced library path 9e-7, 1e-12, 2e-15 relative; block-wise 7e-12,
    # 1e-12, 4e-16 (the block-wise one is the better reference at 0.01 rad/s).
    bal = mg.balanced_frequency_response(L, w)[:, 0, 0]
    blk = mg.loop_frequency_response(blocks, ["tau1"], ["robot"], omega=w)[:, 0, 0]
    assert np.all(np.abs(bal - ref) / np.abs(ref) < [1e-5, 1e-10, 1e-12])
    np.testing.assert_allclose(blk, ref, rtol=1e-10)


def test_balanced_frequency_response_order_and_errors():
    w = np.array([10.0, 0.5, 2.0, 0.5])          # unsorted, repeated
    r = mg.balanced_frequency_response(TEXTBOOK, w)[:, 0, 0]
    np.testing.assert_allclose(r, 1.0 / (1j * w * (1j * w + 1) * (1j * w + 2)), rtol=1e-12)
    with pytest.raises(ValueError, match=r"omega must be a non-empty 1-D array .* \(2, 1\)"):
        mg.balanced_frequency_response(TEXTBOOK, [[1.0], [2.0]])
    with pytest.raises(ValueError, match="A of 'bad' has a non-finite entry \\(nan\\)"):
        mg.balanced_realization(ct.ss([[np.nan]], [[1.0]], [[1.0]], 0, name="bad"))


def test_margins_from_library_path_equal_block_wise(blocks):
    # Responses agree to ~1e-9 near the crossovers, so the interpolated margins must agree
    # far inside 1e-9 relative (measured: 4e-14).
    w = mg.DEFAULT_OMEGA
    for cut, consumers in ((["u1", "u2"], None), (["tau1"], ["robot"]), (["x"], ["controller"])):
        lib = mg.loop_at_a_time(blocks, cut, consumers, w)
        for s in cut:
            ref = mg.siso_margins(mg.loop_frequency_response(blocks, [s], consumers, w)[:, 0, 0], w)
            for k, v in ref.as_dict().items():
                assert lib[s].as_dict()[k] == pytest.approx(v, rel=1e-9), (s, k)
    for cut, consumers in ((["u1", "u2"], None), (["tau1", "tau2"], ["robot"])):
        d = mg.disk_margin(mg.balanced_loop_response(blocks, cut, consumers, w), w)
        ref = mg.disk_margin(mg.loop_frequency_response(blocks, cut, consumers, w), w)
        assert d == pytest.approx(ref, rel=1e-9), cut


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
    # ct.disk_margins evaluates the state-space loop with ct.frequency_response: on the
    # balanced realization it agrees with the block-wise response's disk margin to 1e-14
    # (measured; same grid, same worst point); on the unbalanced one only to 5e-5.
    L = mg.balanced_realization(mg.loop_transfer(blocks, ["u1", "u2"]))
    ref = ct.disk_margins(L, mg.DEFAULT_OMEGA)
    assert d["alpha"] == pytest.approx(float(ref[0]), rel=1e-9)
    assert d["gain_margin_db"] == pytest.approx(float(ref[1]), rel=1e-9)
    assert d["phase_margin_deg"] == pytest.approx(float(ref[2]), rel=1e-9)


def test_mimo_delay_margin_brackets_stability(blocks):
    dm = mg.mimo_delay_margin(blocks, ["u1", "u2"])
    assert 0.0 < dm < 50.0
    L = mg.loop_transfer(blocks, ["u1", "u2"])
    for tau, stable in ((0.9 * dm * 1e-3, True), (1.1 * dm * 1e-3, False)):
        D = mg.delay_block(["a", "b"], tau, 5)
        assert mg.closed_loop_is_stable(ct.ss(L.A, L.B, L.C, L.D) * ct.ss(D.A, D.B, D.C, D.D)) is stable
