"""The round-off sensitivity check (``ibvt_ctrl.analysis.roundoff``) on its planted cases:
robust-eso's run without the scaled layer (it limit-cycles against ±12 V: chaotic) and
robust-eso's defaults (not), and the perturbation itself."""
from __future__ import annotations

import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.analysis import roundoff as ro
from ibvt_ctrl.model.world import project, world_to_camera


def _s0(sc):
    XZ = world_to_camera(np.asarray(sc.pose0[:2]), sc.pose0[2], sc.target.position(0.0))
    return project(XZ, sc.params.camera)


@pytest.mark.parametrize("rel", [1e-12, -2e-12])
def test_perturbation_moves_the_initial_image_point_by_rel_of_itself(rel):
    sc = ib.robot_scenario(2.0, 80.0, t_final=1.0)
    s, s2 = _s0(sc), _s0(ro.perturbed(sc, rel))
    # sideways: x moves by rel·|s|, y (the depth's row) by round-off only
    assert (s2[0] - s[0]) == pytest.approx(rel * np.hypot(*s), rel=1e-3)
    assert abs(s2[1] - s[1]) < 1e-3 * abs(rel) * np.hypot(*s)
    img = ib.paper_scenario()
    assert ro.perturbed(img, rel).s0_px == pytest.approx(tuple(np.array(img.s0_px) * (1 + rel)),
                                                         rel=1e-15)


def test_the_planted_cases():
    sc = ib.robot_scenario(1.0, 0.0, t_final=60.0)
    off = ib.ControllerOptions(voltage_limit=12.0, scaled_layer=False, camera_noise_px=0.0)
    on = ib.ControllerOptions(voltage_limit=12.0, camera_noise_px=0.0)
    chaotic = ro.ensemble_check([sc], "robust-eso", options=off)[0]
    calm = ro.ensemble_check([sc], "robust-eso", options=on)[0]
    assert chaotic["chaotic"] and not calm["chaotic"]
    ex = chaotic["max_abs_error_px_x"]
    # measured 2.6–18 px (the written test's 21.2 px and an AMD EPYC's 4.62 px inside it)
    assert ex.high > 2 * ex.low and "round-off chaotic" in ro.range_text(ex)
    e = calm["max_abs_error_px_x"]
    assert e.high - e.low < 1e-9 and ro.range_text(e) == f"{e.nominal:.2f} px"
