"""Images in the loop: the camera's frame rendered from the true state, and the detector
that finds the target in it (docs/vision.md).

Layer 0 (docs/layers.md): imports :mod:`ibvt_ctrl.params`, ``errors`` and ``validation``
only. OpenCV is imported when a :class:`Renderer` or a :class:`Detector` is built, so that
``import ibvt_ctrl`` does not load it.
"""
from .detect import Detection, Detector
from .geometry import distort, sphere_centre_from_centroid, sphere_image, undistort
from .options import LOST_REASONS, DetectorOptions, RenderOptions
from .render import Renderer, frame_seed

__all__ = ["RenderOptions", "DetectorOptions", "LOST_REASONS", "Detection", "Renderer",
           "Detector", "frame_seed", "sphere_image", "sphere_centre_from_centroid",
           "distort", "undistort"]
