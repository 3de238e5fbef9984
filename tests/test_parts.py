"""The sampled step as named parts (issue 21): the registry's tables, and the recipe for a
new visual estimator proved by one that lives in this file only.

The α-β filter below is registered as a visual estimator without an edit to
``ibvt_ctrl/laws/step.py`` or the loops; it runs through the compiled sampled and batch
engines, and its output is checked against a plain numpy α-β filter run on the points the
camera delivered.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.kernels import code_digest, compiled, kernel
from ibvt_ctrl.laws import options as laws_options
from ibvt_ctrl.laws.controller import ControllerCore
from ibvt_ctrl.laws.layout import STATE_BLOCKS
from ibvt_ctrl.laws.parts import (
    Part,
    VisualEstimator,
    VisualTerms,
    base,
    register_part,
    register_visual_estimator,
    unregister_visual_estimator,
    visual_estimator_names,
)
from ibvt_ctrl.laws.parts.law import V_H, V_LAM, V_PITCH
from ibvt_ctrl.laws.step import CONTROLLER_FLAGS, CONTROLLER_VECTOR
from ibvt_ctrl.model.camera import check_image_point, depth_of_row
from ibvt_ctrl.sim import loop

ALPHA, BETA = 0.5, 0.1      # α-β gains: stable for 0 < α < 1, 0 < β < 4 - 2α
AB_OUTPUTS = ("ab_x_px", "ab_y_px", "ab_vx_px_s", "ab_vy_px_s")


# --------------------------------------------------------------------------- the estimator
def _ab_configure(core, flag, put):
    put("ab_gains", (ALPHA, BETA / core.options.period))
    flag["work_size"] = 4


def _ab_initial(core, meas):
    return {"ab_s": np.asarray(meas, dtype=float)[..., 0:2]}        # at the point, v̂ = 0


def _ab_evaluate(core, blocks, s, Z, image):
    # At the first frame (all the initial state needs) the prior is the point itself.
    check_image_point(s, core.params.camera)
    return VisualTerms(s, Z)


@kernel
def _ab_load(xc, flags, cv, wx, wP):
    return None


@kernel
def _ab_motion(xc, flags, cv, wx, wP, s, Z):
    return (0.0, 0.0)


@kernel
def _ab_gate(xc, flags, cv, wx, wP, sm):
    return False, 0.0


@kernel
def _ab_correct(xc, flags, cv, wx, wP, sm, Zm, image):
    a = flags[AB_AT_S]
    b = flags[AB_AT_V]
    for i in range(2):
        x = xc[a + i]
        v = xc[b + i]
        if image:
            r = sm[i] - x
            x = x + cv[AB_GAINS] * r
            v = v + cv[AB_GAINS + 1] * r
        wx[i] = x
        wx[2 + i] = v
    Z = depth_of_row(wx[1], cv[V_LAM], cv[V_H])
    return 0, (wx[0], wx[1]), Z, (0.0, 0.0), False, (0.0, 0.0), False


@kernel
def _ab_predict(xc, flags, cv, wx, wP, s, J, w, dt, image):
    a = flags[AB_AT_S]
    b = flags[AB_AT_V]
    for i in range(2):
        xc[a + i] = wx[i] + dt * wx[2 + i]
        xc[b + i] = wx[2 + i]


@kernel
def _ab_outputs(out, i0, flags, cv, wx, wP):
    pitch = cv[V_PITCH]
    for i in range(4):
        out[i0 + i] = wx[i] / pitch


ALPHA_BETA = VisualEstimator(
    "alpha-beta",
    Part("alpha-beta", blocks=(("ab_s", "alpha_beta", ("ab_s1", "ab_s2")),
                               ("ab_v", "alpha_beta", ("ab_v1", "ab_v2"))),
         vector=(("ab_gains", 2),)),
    kernels={"load": _ab_load, "motion": _ab_motion, "gate": _ab_gate,
             "correct": _ab_correct, "predict": _ab_predict, "outputs": _ab_outputs},
    outputs=AB_OUTPUTS, configure=_ab_configure, initial=_ab_initial,
    evaluate=_ab_evaluate, needs="alpha_beta")
AB_AT_S = AB_AT_V = AB_GAINS = -1


@pytest.fixture
def alpha_beta(monkeypatch):
    """The α-β estimator registered, and a controller kind "ab-eso" that uses it (the
    paper's adaptive-eso with the filtered point); both gone afterwards."""
    global AB_AT_S, AB_AT_V, AB_GAINS
    digest = code_digest(loop.sampled_loop)
    at = register_visual_estimator(ALPHA_BETA)
    AB_AT_S, AB_AT_V, AB_GAINS = at.flags["at_ab_s"], at.flags["at_ab_v"], at.vector["ab_gains"]
    monkeypatch.setitem(laws_options.CONTROLLERS, "ab-eso", laws_options.ControllerKind(
        True, True, False, visual_estimator="alpha-beta"))
    yield
    unregister_visual_estimator("alpha-beta")
    assert code_digest(loop.sampled_loop) == digest     # the built-in loop's code again


def alpha_beta_reference(points_px, image_ok, dt):
    """The α-β filter in numpy on the delivered points [px]: the posterior ŝ [px] and v̂
    [px/s] at each frame (prior at the first point, v̂ = 0)."""
    x = np.array(points_px[0], dtype=float)
    v = np.zeros(2)
    out = np.empty((len(points_px), 4))
    for k, (z, ok) in enumerate(zip(points_px, image_ok)):
        if ok:
            r = z - x
            x = x + ALPHA * r
            v = v + (BETA / dt) * r
        out[k] = np.concatenate([x, v])
        x = x + dt * v
    return out


# --------------------------------------------------------------------------- tests
def test_the_tables_are_the_parts_rows_in_registration_order():
    # The layout of the built-in parts is the one the controllers have always had
    # (tests/test_layout.py checks each controller's blocks); every flag and vector row
    # belongs to exactly one part.
    names = [p.name for p in base.parts()]
    assert names[:12] == ["registry", "visual-none", "law", "adaptation", "reference",
                          "visual-eso", "kalman-vse", "observers", "memories", "measurement",
                          "command-filter", "analytic"]
    assert [b[0] for b in STATE_BLOCKS] == [
        "delta_hat", "s_ref", "s_hat", "eta_hat", "eta_rate_hat", "vse_x", "vse_P", "x1_hat",
        "eps_hat",
        "z1_hat", "d_hat", "do_cov", "cascade", "w_mem", "tau_mem", "gate_count", "g_hat", "g_eta",
        "w_hist", "w_c", "w_c_dot", "tau_c", "tau_c_dot", "xi1", "xi2"]
    assert len(set(CONTROLLER_FLAGS)) == len(CONTROLLER_FLAGS) == 54     # 29 + 25 blocks
    assert len({n for n, _ in CONTROLLER_VECTOR}) == len(CONTROLLER_VECTOR)
    assert visual_estimator_names() == ("none", "visual-eso", "kalman-vse")


def test_a_part_cannot_take_a_name_or_row_that_is_taken():
    with pytest.raises(ValueError, match=r"part 'law' is registered already"):
        register_part(Part("law"))
    with pytest.raises(ValueError, match=r"vector entry \['lam'\] registered already"):
        register_part(Part("my-part", vector=(("lam", 1),)))
    with pytest.raises(ValueError, match=r"kernels missing \['predict'\]"):
        register_visual_estimator(dataclasses.replace(
            ALPHA_BETA, kernels={k: v for k, v in ALPHA_BETA.kernels.items() if k != "predict"}))
    with pytest.raises(ValueError, match=r"'alpha-beta' is not the last registered"):
        unregister_visual_estimator("alpha-beta")


def test_the_dispatch_is_an_if_on_the_estimator_flag():
    src = base.dispatch_source("correct", 3)
    assert src.splitlines()[1] == f"    kind = flags[{base.F_VISUAL_ESTIMATOR}]"
    assert "if kind == 2:" in src and "elif kind == 1:" in src and "else:" in src
    compile(src, "<dispatch>", "exec")


@pytest.mark.parametrize("engine", ["sampled", "batch"])
def test_a_new_visual_estimator_is_one_module_and_one_registration(alpha_beta, engine):
    sc = ib.paper_scenario(t_final=2.0)
    cam = dataclasses.replace(sc.camera_conditions, noise_px=0.5, drop_prob=0.1, seed=4)
    sc = dataclasses.replace(sc, camera_conditions=cam)
    options = ib.ControllerOptions(period=0.01)
    core = ControllerCore("ab-eso", sc.controller_params, options)
    assert core.output_names[-4:] == AB_OUTPUTS
    assert core.state_names[-4:] == ("ab_s1", "ab_s2", "ab_v1", "ab_v2")
    if engine == "sampled":
        res = ib.simulate(sc, "ab-eso", "sampled", options=options, backend="compiled")
        assert res.info["backend"] == "compiled"
        got = np.column_stack([res.signals[n] for n in AB_OUTPUTS])
        points = np.column_stack([res.signals["x_meas_px"], res.signals["y_meas_px"]])
        image_ok = res.signals["image_ok"] > 0.5
    else:
        batch = ib.simulate_batch([sc, sc], "ab-eso", options=options, keep="traces")
        assert batch.ok.all()
        cols = [batch.output_names.index(n) for n in AB_OUTPUTS]
        got = batch.outputs[:, 0, cols]           # (n_t, run, output)
        np.testing.assert_array_equal(batch.outputs[:, 1, cols], got)    # same run twice
        points = batch.measured[:, 0, 0:2]
        image_ok = batch.measured[:, 0, 2] > 0.5
    assert 0.8 < image_ok.mean() < 0.97           # frames were dropped (p = 0.1)
    want = alpha_beta_reference(points, image_ok, 0.01)
    # The kernel filters in metres and the reference in pixels: the two roundings differ
    # by a few ulps of the point (|s| up to 300 px), amplified by β/Ts in v̂.
    np.testing.assert_allclose(got[:, 0:2], want[:, 0:2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got[:, 2:4], want[:, 2:4], rtol=0, atol=1e-7)
    # and the law used the filtered point: its e1 is ŝ - s_d
    e1 = (np.column_stack([res.signals["e1_x_px"], res.signals["e1_y_px"]])
          if engine == "sampled" else batch.outputs[:, 0, [batch.output_names.index("e1_x_px"),
                                                             batch.output_names.index("e1_y_px")]])
    np.testing.assert_allclose(e1, got[:, 0:2] - np.asarray(sc.sd_px), rtol=0, atol=1e-9)


def test_after_the_registration_the_built_in_loop_is_compiled_again(alpha_beta):
    # The dispatch kernels changed, so the loops' code digest did: a compiled loop of the
    # built-in estimators is not taken for the one with the new estimator.
    assert "alpha-beta" in visual_estimator_names()
    with_ab = compiled(loop.sampled_loop)
    unregister_visual_estimator("alpha-beta")
    try:
        assert compiled(loop.sampled_loop) is not with_ab
    finally:
        register_visual_estimator(ALPHA_BETA)
    assert compiled(loop.sampled_loop) is with_ab


def test_a_named_estimator_with_the_visual_observer_is_refused(alpha_beta):
    sc = ib.paper_scenario(t_final=0.1)
    with pytest.raises(ValueError, match=r"names the visual estimator 'alpha-beta'; it cannot "
                                         r"also have the Kalman VSE or the visual observer"):
        ControllerCore("ab-eso", sc.controller_params,
                       ib.ControllerOptions(period=0.01, visual_observer=True))


def test_register_controller_checks_its_arguments(monkeypatch):
    monkeypatch.setattr(laws_options, "CONTROLLERS", dict(laws_options.CONTROLLERS))
    kind = laws_options.ControllerKind(True, True, False)
    laws_options.register_controller("my-eso", kind)
    assert laws_options.CONTROLLERS["my-eso"] is kind
    with pytest.raises(ValueError, match=r"controller 'my-eso' is registered already"):
        laws_options.register_controller("my-eso", kind)
    with pytest.raises(ValueError, match=r"kind = 3 must be a ControllerKind"):
        laws_options.register_controller("other", 3)
