"""The ramp model of robust-eso's visual observer (``RobustTuning.visual_motion_model =
"ramp"``): the ramp ESO's gains, poles and right-hand side against their closed forms, its
property (no steady error on a disturbance that changes at a constant rate, where the
two-state ESO lags), the engines against one another, and its input checks."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.analysis.metrics import steady_state_metrics
from ibvt_ctrl.laws.controller import ControllerCore
from ibvt_ctrl.laws.eso import (
    DiscreteESO,
    DiscreteRampESO,
    current_form_gains,
    ramp_eso_rhs,
)
from ibvt_ctrl.laws.options import ControllerOptions
from ibvt_ctrl.laws.robust import RobustTuning
from ibvt_ctrl.params import paper_parameters
from ibvt_ctrl.scenario import robot_scenario
from ibvt_ctrl.sensing import CameraConditions

RAMP = RobustTuning(visual_motion_model="ramp")


# =========================================================================== the observer
@pytest.mark.parametrize("rho, Ts, frames", [(150.0, 0.01, 0), (45.0, 0.01, 2),
                                             (11.0, 0.033, 1.5), (300.0, 0.005, 4)])
def test_two_state_gains_are_the_closed_form(rho, Ts, frames):
    # Ackermann's formula on (Φ, HΦ) with H = [1, -D] gives the two-state ESO's gains of
    # laws/eso.py: (1 - p² + (D/Ts)(1 - p)², (1 - p)²/Ts) (visual_eso.delay_frames).
    e = DiscreteESO(rho, Ts)
    k = current_form_gains(rho, Ts, 2, frames * Ts)
    np.testing.assert_allclose(k, [e.l1 + frames * e.l2, e.l2 / Ts], rtol=1e-12)


@pytest.mark.parametrize("rho, Ts, frames", [(150.0, 0.01, 0), (50.0, 0.01, 2),
                                             (5.0, 0.01, 4), (20.0, 0.033, 1)])
def test_ramp_eso_poles_are_the_image_of_the_triple_pole(rho, Ts, frames):
    e = DiscreteRampESO(rho, Ts, frames * Ts)
    p = np.exp(-rho * Ts)
    # A triple root moves by the cube root of the rounding (1e-16 → ~5e-6 of p): 1e-4.
    np.testing.assert_allclose(e.poles, p, rtol=0, atol=1e-4)
    # the characteristic polynomial itself, (z - p)³, to round-off
    Phi = np.array([[1.0, Ts, 0.5 * Ts * Ts], [0.0, 1.0, Ts], [0.0, 0.0, 1.0]])
    D = frames * Ts      # x1(t - D) = x1 - D·x2 + (D²/2)·x3: the ramp's delayed point
    M = (np.eye(3) - e.gains.reshape(3, 1) @ np.array([[1.0, -D, 0.5 * D * D]])) @ Phi
    np.testing.assert_allclose(np.poly(M), np.poly([p, p, p]), rtol=0, atol=1e-12)


def test_ramp_eso_rhs_has_the_triple_pole():
    # The estimation error of the continuous ramp ESO (laws/eso.py) with a true state at
    # rest (x = 0, y = 0, F = 0) is the estimate itself, so the error dynamics' matrix is
    # read column by column from the right-hand side: its polynomial is (s + ρ)³.
    rho = 7.0
    A = np.zeros((3, 3))
    for j in range(3):
        x = np.zeros(3)
        x[j] = 1.0
        A[:, j] = [np.ravel(v)[0] for v in ramp_eso_rhs([x[0]], [x[1]], [x[2]], [0.0],
                                                         [0.0], rho)]
    np.testing.assert_allclose(A, [[-3 * rho, 1.0, 0.0], [-3 * rho**2, 0.0, 1.0],
                                   [-(rho**3), 0.0, 0.0]], rtol=1e-15)
    np.testing.assert_allclose(np.poly(A), [1.0, 3 * rho, 3 * rho**2, rho**3], rtol=1e-12)
    # per-channel bandwidths and the known part F: x̂1̇ = F + x̂2 - 3ρ(x̂1 - y)
    a, b, c = ramp_eso_rhs(np.array([[1.0, 2.0]]), np.array([[0.5, 0.0]]),
                           np.array([[0.0, 3.0]]), np.array([[0.0, 2.0]]),
                           np.array([[0.25, -1.0]]), np.array([2.0, 5.0]))
    np.testing.assert_allclose(a, [[0.25 + 0.5 - 6.0, -1.0]], rtol=1e-15)
    np.testing.assert_allclose(b, [[-12.0, 3.0]], rtol=1e-15)
    np.testing.assert_allclose(c, [[-8.0, 0.0]], rtol=1e-15)


def _follow_ramp(obs, frames, a=0.3, b=0.05, n=1500, Ts=0.01):
    """Run a discrete observer (two-state or ramp) on x1 = a·t + b·t²/2 (η = a + b·t, F = 0)
    seen ``frames`` late and moved forward by D·x̂2⁻, as the measurement path does; the
    errors (x̂ - x) at the last frame, after its correction."""
    D = frames * Ts
    x = (0.0,) * (3 if isinstance(obs, DiscreteRampESO) else 2)
    for k in range(n):
        t = k * Ts
        y = a * (t - D) + 0.5 * b * (t - D) ** 2 + D * x[1]
        x = obs.correct(*x, y)
        err = (x[0] - (a * t + 0.5 * b * t * t), x[1] - (a + b * t)) + (
            (x[2] - b,) if len(x) == 3 else ())
        x = obs.predict(*x, 0.0) if len(x) == 3 else obs.predict(*x, y, 0.0)
    return np.array(err)


@pytest.mark.parametrize("frames", [0, 2, 4])
def test_the_ramp_eso_follows_a_ramp_the_two_state_eso_lags(frames):
    # The ramp ESO's model is exact for a ramp of η (with the delay's D²/2·x̂3 in its
    # innovation), so all three of its errors decay as p^k, to round-off (p^1500 =
    # exp(-300)). The two-state ESO holds η̂ over a frame: its error settles at the steady
    # state of its error recursion e = (I - KH)(Φe + g) - K·D²b/2, g the ramp's step over
    # a frame [bTs²/2, bTs] (about -2b/ρ of η at low ρTs).
    rho, Ts, b = 20.0, 0.01, 0.05
    D = frames * Ts
    err = _follow_ramp(DiscreteRampESO(rho, Ts, D), frames, b=b)
    np.testing.assert_allclose(err, 0.0, rtol=0, atol=1e-9)
    two = DiscreteESO(rho, Ts)
    K = current_form_gains(rho, Ts, 2, D).reshape(2, 1)
    M = np.eye(2) - K @ np.array([[1.0, -D]])
    e_ss = np.linalg.solve(np.eye(2) - M @ np.array([[1.0, Ts], [0.0, 1.0]]),
                           M @ np.array([0.5 * b * Ts * Ts, b * Ts])
                           - K[:, 0] * (0.5 * D * D * b))   # (its point's D²/2·η̇ unmodelled)
    two_err = _follow_ramp(_DelayedESO(two, D), frames, b=b)
    np.testing.assert_allclose(two_err, -e_ss, rtol=1e-9)
    assert abs(two_err[1]) > 0.9 * 2 * b / rho           # a lag the ramp ESO does not have


class _DelayedESO:
    """The two-state current-form ESO with the gains placed for a delay D (what the visual
    observer's configure puts in the kernel: l1 + (D/Ts)l2, l2/Ts)."""

    def __init__(self, eso, D):
        self.eso, self.k = eso, current_form_gains(eso.rho, eso.period, 2, D)

    def correct(self, x1, x2, y):
        innov = y - x1
        return x1 + self.k[0] * innov, x2 + self.k[1] * innov

    def predict(self, x1, x2, y, known):
        return self.eso.predict(x1, x2, y, known)


# =========================================================================== the controller
def test_the_ramp_model_adds_its_states_and_refuses_other_forms():
    P = paper_parameters()
    core = ControllerCore("robust-eso", P, ControllerOptions(period=0.01, robust=RAMP))
    assert core.visual_ramp and isinstance(core.visual_esos[0], DiscreteRampESO)
    assert {"eta_rate_hat1", "eta_rate_hat2"} <= set(core.state_names)
    plain = ControllerCore("robust-eso", P, ControllerOptions(period=0.01))
    assert not plain.visual_ramp and "eta_rate_hat1" not in plain.state_names
    # the delay the observer's gains are placed for: the known latency, in seconds
    late = ControllerCore("robust-eso", P, ControllerOptions(period=0.01, robust=RAMP,
                                                             known_latency_frames=2,
                                                             measurement="raw"))
    assert late.visual_esos[0].delay_s == pytest.approx(0.02)
    with pytest.raises(ValueError, match=r"visual_motion_model = 'ramp' with eso_form = "
                                         r"'zoh': the ramp ESO has the 'current' form only"):
        ControllerCore("robust-eso", P, ControllerOptions(period=0.01, robust=RAMP,
                                                          eso_form="zoh"))
    with pytest.raises(ValueError, match=r"RobustTuning\.visual_motion_model = 'quadratic' "
                                         r"must be one of \('constant', 'ramp'\)"):
        RobustTuning(visual_motion_model="quadratic")
    with pytest.raises(ValueError, match=r"order = 4 must be 2 or 3"):
        current_form_gains(10.0, 0.01, 4)
    with pytest.raises(ValueError, match=r"current_form_gains\.delay_s = -0\.01 must be >= 0"):
        current_form_gains(10.0, 0.01, 3, -0.01)
    with pytest.raises(ValueError, match=r"DiscreteRampESO\.rho = True is not a real number"):
        DiscreteRampESO(True, 0.01)
    with pytest.raises(ValueError, match=r"DiscreteRampESO\.form = 'zoh'"):
        DiscreteRampESO(10.0, 0.01, form="zoh")


def _engines_agree(sc, o, backends):
    runs = {be: ib.simulate(sc, "robust-eso", "sampled", options=o, backend=be)
            for be in ("compiled",) + backends}
    ref = runs["compiled"]
    for be in backends:
        res = runs[be]
        assert set(res.signals) == set(ref.signals), be
        np.testing.assert_allclose(res.s_px, ref.s_px, rtol=0, atol=1e-8, err_msg=be)
        for name in ("u1", "u2"):
            np.testing.assert_allclose(res[name], ref[name], rtol=0, atol=1e-8 * 12.0,
                                       err_msg=be)
        for name in ("eps_hat1", "d_hat2"):
            np.testing.assert_allclose(res[name], ref[name], rtol=1e-8,
                                       atol=1e-8 * np.max(np.abs(ref[name])), err_msg=be)
    return ref


def test_compiled_numpy_and_reference_engines_agree_with_the_ramp_model():
    # 2 s of the robot scenario at ±12 V through a camera 2 frames late that drops a fifth
    # of its frames, the ramp model on: the compiled and numpy loops run the same kernels;
    # the reference engine restates the loop (camera, step order, state update, plant) in
    # numpy and calls the observer through DiscreteRampESO, the same kernels (their maths
    # is tested above), on the raw path with the latency not told; with it told (the gains
    # placed for it, the point moved across it), compiled against numpy. They differ in
    # rounding only; 1e-8 px/V is far below what the model changes (> 1e-3 V).
    sc = robot_scenario(2.0, 60.0, t_final=2.0)
    sc = sc.replace(camera_conditions=CameraConditions(latency_frames=2, drop_prob=0.2,
                                                       seed=5))
    tuning = RobustTuning(visual_bandwidth=(40.0, 8.0), visual_motion_model="ramp")
    o = ControllerOptions(voltage_limit=12.0, camera_noise_px=0.0, measurement="raw",
                          robust=tuning)
    ref = _engines_agree(sc, o, ("numpy", "reference"))
    plain = ib.simulate(sc, "robust-eso", "sampled", options=dataclasses.replace(
        o, robust=RobustTuning(visual_bandwidth=(40.0, 8.0))))
    assert np.max(np.abs(plain["u1"] - ref["u1"])) > 1e-3      # (the model changes the run)
    _engines_agree(sc, dataclasses.replace(o, known_latency_frames=2), ("numpy",))


def test_the_ramp_model_cuts_the_lag_on_the_walking_target():
    # robust-eso on the robot scenario (its target walks: ε varies at 0.18 and 0.55 rad/s),
    # an ideal camera, ±12 V (a settled run, far from the limit: not round-off chaotic),
    # slow observers (50, 5 rad/s) so that their lag is most of the error. Measured
    # 2026-12-24 (120 s, error window from 20 s): max |e| x 0.248 → 0.069 px, y 0.658 →
    # 0.143 px. The test asks for half, far from both.
    sc = robot_scenario(2.0, 0.0, t_final=120.0)
    err = {}
    for model in ("constant", "ramp"):
        o = ControllerOptions(camera_noise_px=0.0, voltage_limit=12.0, robust=RobustTuning(
            visual_bandwidth=(50.0, 5.0), visual_motion_model=model))
        err[model] = steady_state_metrics(ib.simulate(sc, "robust-eso", "sampled",
                                                      options=o))["max_abs_error_px"]
    assert err["constant"]["y"] > 0.4
    for axis in ("x", "y"):
        assert err["ramp"][axis] < 0.5 * err["constant"][axis], axis


def test_the_continuous_controller_takes_the_ramp_model():
    # The python-control block of robust-eso with the ramp model has the η̂ rate among its
    # states (their rates are ramp_eso_rhs's, tested above), and 1 s of the paper scenario
    # runs and differs from the constant model's.
    sc = ib.paper_scenario(t_final=1.0)
    runs = {}
    for model in ("constant", "ramp"):
        o = ControllerOptions(camera_noise_px=0.0, robust=RobustTuning(
            visual_bandwidth=30.0, visual_motion_model=model))
        block = ib.make_controller("robust-eso", sc.controller_params, options=o)
        assert ("eta_rate_hat1" in block.state_labels) == (model == "ramp")
        runs[model] = ib.simulate(sc, "robust-eso", "python-control", options=o)
    a, b = runs["constant"]["u1"], runs["ramp"]["u1"]
    assert np.all(np.isfinite(b)) and np.max(np.abs(a - b)) > 1e-3
