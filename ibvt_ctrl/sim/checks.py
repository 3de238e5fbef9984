"""Checks of finished trajectories: the first time a model condition fails."""
from __future__ import annotations

import numpy as np

from ..errors import DivergenceError, TargetLostError
from ..model.camera import in_field_of_view
from ..params import CameraParams

__all__ = ["check_trajectory"]


def check_trajectory(t, states, state_names, camera: CameraParams, fov: bool = True) -> None:
    """Raise at the first sample where a trajectory is non-finite or loses the target.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Times [s].
    states : ndarray, shape (N, n)
        State trajectory; must contain the columns ``x`` and ``y`` [m].
    state_names : sequence of str
        Names of the columns of ``states``.
    camera : CameraParams
    fov : bool
        Also require the image point to stay inside the image.

    Raises
    ------
    DivergenceError
        A state is not finite (names the first such signal and the time).
    TargetLostError
        The image point leaves the image or reaches ``y <= 0``.
    """
    states = np.asarray(states, dtype=float)
    names = list(state_names)
    finite = np.isfinite(states)
    if not finite.all():
        k = int(np.argmin(finite.all(axis=1)))
        col = int(np.argmin(finite[k]))
        raise DivergenceError("state is not finite", t=t[k], state=states[k],
                              signal=names[col])
    s = states[:, [names.index("x"), names.index("y")]]
    ok = (in_field_of_view(s, camera) if fov else True) & (s[:, 1] > 0.0)
    if not ok.all():
        k = int(np.argmin(ok))
        px = camera.to_px(s[k])
        raise TargetLostError(
            f"target left the {camera.resolution[0]}×{camera.resolution[1]} image at "
            f"s = [{px[0]:.1f}, {px[1]:.1f}] px", t=t[k], state=states[k], signal="x, y")
