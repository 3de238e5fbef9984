"""The camera's per-frame draws and the frame grids, computed at once, against their
definitions frame by frame (the same numbers to the last bit)."""
import numpy as np
import pytest

from ibvt_ctrl.sensing import CameraConditions, _camera_errors, camera_errors_px
from ibvt_ctrl.sim.sampling import frame_grids


@pytest.mark.parametrize("cond", [
    CameraConditions(noise_px=0.7, outlier_prob=0.05, outlier_px=20.0),
    CameraConditions(noise="student-t", noise_dof=3.0, noise_px=0.5, outlier_prob=0.2,
                     outlier_px=5.0),
    CameraConditions(),
])
def test_camera_errors_are_the_frame_by_frame_draws(cond):
    noise, outlier = camera_errors_px(cond, 500, np.random.default_rng(7))
    rng = np.random.default_rng(7)
    for k in range(500):
        n_k, o_k = _camera_errors(cond, (2,), rng)
        assert noise[k].tobytes() == n_k.tobytes() and outlier[k].tobytes() == o_k.tobytes()


@pytest.mark.parametrize("substeps", [None, 3])
def test_frame_grids_are_each_interval_s_points(rng, substeps):
    t = np.arange(301) * 0.01
    t[1:-1] += rng.uniform(-0.2, 0.2, 299) * 0.01
    n_sub, offsets, grid = frame_grids(t, 1e-3, substeps)
    assert offsets[0] == 0 and offsets[-1] == grid.size
    for k, m in enumerate(n_sub):
        dt = t[k + 1] - t[k]
        expected = t[k] + np.arange(2 * m + 1) * (dt / (2 * m))
        assert grid[offsets[k]:offsets[k + 1]].tobytes() == expected.tobytes()
