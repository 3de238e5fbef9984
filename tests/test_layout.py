"""The controller's state layout: one table (laws/layout.py), everything derived from it."""
import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.laws.controller import ControllerCore
from ibvt_ctrl.laws.kalman import KalmanVSEParams
from ibvt_ctrl.laws.layout import STATE_BLOCKS, ControllerLayout
from ibvt_ctrl.laws.step import CONTROLLER_FLAGS

P = ib.paper_parameters()
SAMPLED = ib.ControllerOptions(period=0.01)
#: Told its camera is ideal: the designs these layouts were written for (no gate, memories).
IDEAL = ib.ControllerOptions(period=0.01, camera_noise_px=0.0)

CASES = {
    "adaptive-eso": (SAMPLED, ("delta_hat", "x1_hat", "eps_hat", "z1_hat", "d_hat", "w_mem",
                               "tau_mem"), 14),
    "backstepping": (SAMPLED, ("w_mem", "tau_mem"), 4),
    # The Kalman VSE: 4 states and 16 covariance entries (random walk) ...
    "kalman-vse": (IDEAL, ("vse_x", "vse_P", "x1_hat", "eps_hat", "z1_hat", "d_hat",
                           "w_mem", "tau_mem"), 4 + 16 + 8 + 4),
    # robust-eso through a real camera told 0.5 px: the gate's counters, the command filters
    "robust-eso": (ib.ControllerOptions(period=0.01, camera_noise_px=0.5),
                   ("delta_hat", "s_hat", "eta_hat", "x1_hat", "eps_hat", "z1_hat",
                    "d_hat", "gate_count", "g_hat", "g_eta", "w_c", "w_c_dot", "tau_c",
                    "tau_c_dot", "xi1", "xi2"), 2 + 4 + 8 + 3 + 4 + 12),
}


@pytest.mark.parametrize("name", list(CASES))
def test_state_names_offsets_and_kernel_flags_come_from_the_table(name):
    options, blocks, size = CASES[name]
    core = ControllerCore(name, P, options)
    assert tuple(b.name for b in core.layout.blocks) == blocks
    assert core.layout.size == size == len(core.state_names)
    flags, _ = core.kernel_vectors()
    for block, _, _ in STATE_BLOCKS:
        # the compiled step reads the offsets the layout computed (-1: no such block)
        assert flags[CONTROLLER_FLAGS.index(f"at_{block}")] == core.layout.offset(block)
    offset = 0
    for b in core.layout.blocks:
        assert b.offset == offset and core.state_names[offset:offset + b.size] == b.names
        offset += b.size


def test_a_block_sized_by_the_options_and_the_kalman_observers():
    # ... and 6 + 36 (constant velocity), plus 12 covariances for Kalman observers.
    kalman = KalmanVSEParams(model="constant-velocity", disturbance_observer="kalman")
    core = ControllerCore("kalman-vse", P, ib.ControllerOptions(period=0.01, kalman=kalman,
                                                                camera_noise_px=0.0))
    assert core.layout.size == 6 + 36 + 8 + 12 + 4
    assert core.state_names[:6] == ("vse_x", "vse_y", "vse_theta1", "vse_theta2",
                                    "vse_theta_dot1", "vse_theta_dot2")
    assert core.layout.offset("do_cov") == 6 + 36 + 8
    assert core.state_names[core.layout.offset("do_cov")] == "eso1_p111"   # observer 1, p11, channel 1


def test_split_and_join_are_inverse_and_check_their_input(rng):
    core = ControllerCore("kalman-vse", P, IDEAL)
    state = rng.normal(size=(3, core.layout.size))          # a batch of three
    parts = core.layout.split(state)
    assert parts["vse_P"].shape == (3, 4, 4) and parts["w_mem"].shape == (3, 2)
    np.testing.assert_array_equal(core.layout.join(parts), state)
    np.testing.assert_array_equal(parts["eps_hat"], state[:, 22:24])
    with pytest.raises(ValueError, match=r"controller state has 5 entries; this controller "
                                         r"has 32"):
        core.layout.split(np.zeros(5))
    with pytest.raises(ValueError, match=r"state blocks \['delta_hat'\] are not in this "
                                         r"controller's layout"):
        core.layout.join({"delta_hat": np.zeros(2)})
    # a block left out (or None) is zero
    joined = core.layout.join({"w_mem": np.ones(2), "delta_hat": None})
    assert joined.sum() == 2.0 and joined[core.layout.offset("w_mem")] == 1.0


def test_the_layout_of_a_part_set():
    layout = ControllerLayout({"bound_estimator", "command_memories"})
    assert layout.state_names == ("delta_hat1", "delta_hat2", "w_mem1", "w_mem2", "tau_mem1",
                                  "tau_mem2")
    # command-filtered backstepping: the filters and compensating signals for the memories
    cf = ControllerLayout({"bound_estimator", "command_filter"})
    assert cf.state_names == ("delta_hat1", "delta_hat2", "w_c1", "w_c2", "w_c_dot1",
                              "w_c_dot2", "tau_c1", "tau_c2", "tau_c_dot1", "tau_c_dot2",
                              "xi1_1", "xi1_2", "xi2_1", "xi2_2")
    assert layout.offset("vse_x") == -1 and not layout.has("vse_x") and layout.vse_dim == 0


def test_an_unknown_part_is_refused():
    with pytest.raises(ValueError, match=r"controller parts \['bound_estimatr'\] are not "
                                         r"among \['bound_estimator', "):
        ControllerLayout({"bound_estimatr"})
