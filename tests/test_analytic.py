"""``derivative = "analytic"`` (``ibvt_ctrl/laws/analytic.py``): ϖ̇_d and τ̇_d are the
derivatives of the virtual commands along the controller's model of the loop, checked
against the commands evaluated along an accurately integrated trajectory of that model;
the engines agree on it; it runs in continuous time."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ibvt_ctrl as ib
from ibvt_ctrl.kernels import components, matrix_components, stack
from ibvt_ctrl.laws import ControllerCore, ControllerOptions
from ibvt_ctrl.laws.backstepping import bound_rate
from ibvt_ctrl.laws.robust import RobustTuning, bounded_rate
from ibvt_ctrl.model.camera import depth, interaction_matrices
from ibvt_ctrl.model.robot import wheel_acceleration
from ibvt_ctrl.sensing import CameraConditions


def _core(controller="robust-eso", **kw):
    sc = ib.robot_scenario(2.0, 80.0, t_final=20.0)
    opts = ControllerOptions(period=0.01, voltage_limit=12.0, derivative="analytic",
                             measurement="raw", camera_noise_px=0.5,
                             robust=RobustTuning(law_point="measured"), **kw)
    return ControllerCore(controller, sc.params, opts), sc


#: An operating point off the desired one: s - s_d = (3, -1) px, wheels moving, torques,
#: δ̂, η̂ and ε̂ all nonzero (none of the terms of the flow vanishes); at (20, -5) px the
#: command limits scale ϖ_d (the faster wheel's command held at its cap).
E1_PX = np.array([3.0, -1.0])
W = np.array([3.0, 2.4])
TAU = np.array([0.4, 0.3])
DELTA_HAT = np.array([0.5, 0.3])
ETA_HAT = np.array([1.5e-4, -2e-5])
EPS_HAT = np.array([0.2, -0.1])


def _state(core, sc, s, w, delta_hat):
    """(controller state, measurement) at the point s, ϖ, δ̂, with the observers' first
    states at the measured values (zero innovations: their estimates are held)."""
    cam = sc.params.camera
    sd = np.asarray(sc.sd)
    meas = np.concatenate([s, [float(depth(s, cam))], w, TAU, sd])
    blocks = core.layout.split(core.initial_state(meas))
    blocks = {k: np.array(v, dtype=float) for k, v in blocks.items()}
    given = dict(s_hat=s.copy(), eta_hat=ETA_HAT.copy(), delta_hat=delta_hat.copy(),
                 eps_hat=EPS_HAT.copy(), d_hat=np.zeros(2))
    blocks.update({k: v for k, v in given.items() if core.layout.has(k)})
    x = core.layout.join(blocks)
    t = core.evaluate(x, meas)                     # e2 at this point: the ESO's x̂1
    blocks["x1_hat"] = np.asarray(t.e2)
    return core.layout.join(blocks), meas


def _flow(core, sc):
    """The model's flow in (s, ϖ, δ̂), restated with the numpy model functions (τ, η̂, ε̂
    held; Z the depth of the row, recomputed at each point)."""
    p = sc.params
    rob = core.options.robust
    sd = np.asarray(sc.sd)
    eta = ETA_HAT if core.has_visual_compensation else np.zeros(2)   # (the paper's: none)

    def rhs(_t, x):
        s, w, dh = x[0:2], x[2:4], x[4:6]
        Phi, T = interaction_matrices(s, p.camera)
        J = T @ p.robot.J_bar_matrix
        s_dot = J @ w + eta
        w_dot = stack(*wheel_acceleration(w[0], w[1], TAU[0], TAU[1], EPS_HAT[0], EPS_HAT[1],
                                          p.robot.coriolis_coeff,
                                          matrix_components(p.robot.B_matrix)))
        rate = bound_rate(Phi, s - sd, core.W_inv)
        d_dot = rate
        if core.modifications["bounded_adaptation"]:
            d_dot = stack(*bounded_rate(components(dh), components(rate),
                                        components(s - sd), 0.0, rob.leakage, rob.delta_max))
        return np.concatenate([s_dot, w_dot, d_dot])
    return rhs


def _along(core, sc, delta_t, e1_px):
    """ϖ_d and τ_d at t = ±delta_t, ±delta_t/2 along the integrated flow."""
    s0 = np.asarray(sc.sd) + sc.params.camera.from_px(e1_px)
    x0 = np.concatenate([s0, W, DELTA_HAT])
    out = {}
    for sign in (1.0, -1.0):
        ts = sign * np.array([delta_t / 2, delta_t])
        sol = solve_ivp(_flow(core, sc), (0.0, ts[-1]), x0, t_eval=ts, method="DOP853",
                        rtol=1e-13, atol=1e-16)
        for k, tk in enumerate(ts):
            x = sol.y[:, k]
            state, meas = _state(core, sc, x[0:2], x[2:4], x[4:6])
            t = core.evaluate(state, meas)
            out[tk] = (np.asarray(t.w_d), np.asarray(t.tau_d))
    state, meas = _state(core, sc, s0, W, DELTA_HAT)
    return core.evaluate(state, meas), out


def _richardson(values, delta_t, i):
    """d/dt at 0 from central differences at δ and δ/2, extrapolated (error O(δ⁴))."""
    d1 = (values[delta_t][i] - values[-delta_t][i]) / (2 * delta_t)
    d2 = (values[delta_t / 2][i] - values[-delta_t / 2][i]) / delta_t
    return (4 * d2 - d1) / 3


@pytest.mark.parametrize("controller, e1_px", [
    ("robust-eso", E1_PX), ("adaptive-eso", E1_PX), ("robust-eso", np.array([20.0, -5.0]))],
    ids=["robust-eso", "adaptive-eso", "robust-eso-scaled-command"])
def test_the_derivatives_are_those_of_the_commands_along_the_model(controller, e1_px):
    core, sc = _core(controller)
    t0, along = _along(core, sc, 2e-3, e1_px)
    w_d_dot = _richardson(along, 2e-3, 0)
    tau_d_dot = _richardson(along, 2e-3, 1)
    assert np.all(np.abs(tau_d_dot) > 0.01)                      # (not a trivial point)
    # the scaled command: both wheels by one factor, the faster one's command at its cap
    capped = np.isclose(np.abs(t0.w_d), core.wheel_speed_limit, rtol=1e-12)
    assert capped.any() == (e1_px[0] == 20.0)
    assert np.all(np.abs(w_d_dot[~capped]) > 0.01)
    # The kernel's chain rule (ϖ̇_d) and central difference (τ̇_d, h = 1e-4 s) against the
    # trajectory's extrapolated differences (δ = 2 ms, O(δ⁴)): round-off and truncation of
    # both below 1e-6 of the largest entry.
    for got, want in ((t0.w_d_dot, w_d_dot), (t0.tau_d_dot, tau_d_dot)):
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6 * np.abs(want).max())


def test_analytic_has_no_memories_and_reads_no_past_command():
    core, sc = _core()
    assert not core.layout.has("w_mem") and not core.layout.has("w_c")
    state, meas = _state(core, sc, np.asarray(sc.sd) + sc.params.camera.from_px(E1_PX), W,
                         DELTA_HAT)
    a = core.evaluate(state, meas, elapsed=0.01)
    b = core.evaluate(state, meas, elapsed=0.002)     # a backward difference would change
    np.testing.assert_array_equal(a.tau_d_dot, b.tau_d_dot)


@pytest.mark.parametrize("controller, noise_px", [
    ("robust-eso", 0.5), ("kalman-vse", 0.5), ("backstepping", None)])
def test_compiled_equals_reference_with_analytic_derivatives(controller, noise_px):
    # The robot at ±12 V through 0.5 px of noise; the standard backstepping on the paper
    # scenario without a limit. (adaptive-eso's paper layer, 3e-6 m, is nearly a sign
    # function: its derivative along the flow is δ̂|Φ|²/ϵ times the image speed, and the
    # analytic law diverges within 50 ms of the paper scenario: docs/real-camera.md.)
    if noise_px is None:
        sc = ib.paper_scenario(t_final=2.0)
        opts = ControllerOptions(derivative="analytic")
    else:
        sc = ib.robot_scenario(2.0, 80.0, t_final=3.0)
        sc = sc.replace(camera_conditions=CameraConditions(noise_px=noise_px, seed=4))
        opts = ControllerOptions(voltage_limit=12.0, derivative="analytic",
                                 measurement="raw", camera_noise_px=noise_px)
    sc = sc.replace(controller_options=opts)
    fast = ib.simulate(sc, controller, "sampled", backend="compiled")
    ref = ib.simulate(sc, controller, "sampled", backend="reference")
    # (the reference integrates the plant with its own numpy RK4: round-off grows through
    # the closed loop, as in tests/test_real_camera.py)
    np.testing.assert_allclose(ref.e1_px, fast.e1_px, atol=1e-7)
    np.testing.assert_allclose(ref["u1"], fast["u1"], atol=1e-6)


def test_continuous_analytic_controller_tracks_the_paper_target():
    # The classic backstepping: the continuous python-control loop with the derivatives
    # along the model (no filter), against the sampled one at 1 ms.
    sc = ib.paper_scenario(t_final=2.0)
    cont = ib.simulate(sc, "backstepping", "python-control",
                       options=ControllerOptions(derivative="analytic"))
    samp = ib.simulate(sc.replace(dt=0.001), "backstepping", "sampled",
                       options=ControllerOptions(derivative="analytic",
                                                 motor_zoh_compensation=False))
    # (1 ms frames against continuous time: the ZOH's lag, about Ts/2 on fast signals)
    err_c = np.abs(cont.e1_px[cont.t >= 1.0]).max(axis=0)
    err_s = np.abs(samp.e1_px[samp.t >= 1.0]).max(axis=0)
    assert np.all(err_c < 100.0)
    np.testing.assert_allclose(err_s, err_c, rtol=0.05, atol=0.05)


def test_analytic_is_a_derivative_option():
    with pytest.raises(ValueError, match=r"derivative = 'numeric' must be one of .*analytic"):
        ControllerOptions(derivative="numeric")
