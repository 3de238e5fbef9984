"""A run as an MCAP file a robotics viewer opens (Foxglove: ``docs/viewer.md``).

:func:`write_mcap` writes a :class:`~ibvt_ctrl.sim.result.SimulationResult` with
foxglove-sdk: for a world-frame run the robot's pose and the target as Foxglove
``FrameTransforms`` on ``/tf`` (protobuf; the frames ``world``, ``robot``, ``camera`` and
``target``, z up, the motion plane ``(p_x, p_z)`` as the viewer's ``(x, y)``), and for every
run the image point, the errors, the voltages, the wheels and the estimates on JSON
channels, one message per sample at its simulated time. A rendered run's camera frames are
rendered again from its states (the project's renderer, the run's render options, the image
velocity from the sampled trajectory) every ``image_every``-th frame and written as PNG
``CompressedImage`` messages on ``/camera/image``.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["JSON_TOPICS", "write_mcap"]

#: The JSON channels: topic -> the result's signals on it (those the run has).
JSON_TOPICS = {
    "/image_point": ("x_px", "y_px", "x_d_px", "y_d_px", "x_meas_px", "y_meas_px", "image_ok"),
    "/errors": ("e1_x_px", "e1_y_px", "e2_1", "e2_2", "e3_1", "e3_2"),
    "/voltages": ("u1", "u2", "u_cmd1", "u_cmd2"),
    "/wheels": ("w1", "w2", "tau1", "tau2", "v", "omega"),
    "/estimates": ("delta_hat1", "delta_hat2", "eps_hat1", "eps_hat2", "d_hat1", "d_hat2"),
}


def _yaw_quaternion(yaw: float):
    from foxglove import messages as m

    return m.Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


def _signal(res, name):
    cam = res.scenario.params.camera
    if name in ("x_px", "y_px"):
        return res[name[0]] / cam.pixel_pitch
    if name in ("x_d_px", "y_d_px"):
        return np.full(res.t.shape, res.scenario.sd_px[0 if name[0] == "x" else 1])
    return res.signals.get(name)


def _frames(res, image_every: int):
    """``(k, png bytes)`` of the rendered run's frames, every ``image_every``-th."""
    import cv2

    from ..vision import Renderer

    cond = res.scenario.camera_conditions
    cam = res.scenario.params.camera
    renderer = Renderer(cam, cond.render)
    s_px = np.column_stack([res["x"], res["y"]]) / cam.pixel_pitch
    s_dot = np.gradient(s_px, res.t, axis=0)
    Z = np.asarray(res["Z"], dtype=float)
    Z_dot = np.gradient(Z, res.t)
    for k in range(0, res.t.size, int(image_every)):
        if not (np.all(np.isfinite(s_px[k])) and Z[k] > cond.render.target_radius_m):
            continue
        img = renderer.render(tuple(s_px[k]), float(Z[k]), tuple(s_dot[k]), float(Z_dot[k]),
                              float(res.t[k]), k)
        ok, buf = cv2.imencode(".png", img)
        if ok:
            yield k, buf.tobytes()


def write_mcap(res, path, *, overwrite: bool = True, image_every: int = 10) -> dict:
    """Write ``res`` to ``path`` (module notes); returns ``{topic: messages written}``.
    ``image_every``: a rendered run's every k-th frame as an image (0: none)."""
    import foxglove
    from foxglove import messages as m
    from foxglove.channels import FrameTransformsChannel

    path = Path(path)
    t_ns = np.round(np.asarray(res.t, dtype=float) * 1e9).astype(np.int64)
    counts = {}
    world = res.scenario.target is not None and "psi" in res.signals
    cam = res.scenario.params.camera
    with foxglove.open_mcap(str(path), allow_overwrite=overwrite):
        channels = {}
        for topic, names in JSON_TOPICS.items():
            cols = {n: _signal(res, n) for n in names}
            cols = {n: np.asarray(v, dtype=float) for n, v in cols.items() if v is not None}
            if not cols:
                continue
            schema = {"type": "object", "title": topic.strip("/"),
                      "properties": {n: {"type": "number"} for n in cols}}
            channels[topic] = (foxglove.Channel(topic, message_encoding="json", schema=schema),
                               cols)
            counts[topic] = 0
        tf = FrameTransformsChannel("/tf") if world else None
        if world:
            q = np.asarray(res.scenario.target.position(res.t), dtype=float)
            counts["/tf"] = 0
        for k, tk in enumerate(t_ns):
            for topic, (ch, cols) in channels.items():
                msg = {n: (float(v[k]) if np.isfinite(v[k]) else None) for n, v in cols.items()}
                ch.log(msg, log_time=int(tk))
                counts[topic] += 1
            if world:
                stamp = m.Timestamp(sec=int(tk // 10**9), nsec=int(tk % 10**9))
                yaw = 0.5 * math.pi - float(res["psi"][k])
                robot = m.FrameTransform(
                    timestamp=stamp, parent_frame_id="world", child_frame_id="robot",
                    translation=m.Vector3(x=float(res["px"][k]), y=float(res["pz"][k]),
                                          z=0.0),
                    rotation=_yaw_quaternion(yaw))
                camera = m.FrameTransform(
                    timestamp=stamp, parent_frame_id="robot", child_frame_id="camera",
                    translation=m.Vector3(x=0.0, y=0.0, z=float(cam.height)),
                    rotation=_yaw_quaternion(0.0))
                target = m.FrameTransform(
                    timestamp=stamp, parent_frame_id="world", child_frame_id="target",
                    translation=m.Vector3(x=float(q[k, 0]), y=float(q[k, 1]), z=0.0),
                    rotation=_yaw_quaternion(0.0))
                tf.log(m.FrameTransforms(transforms=[robot, camera, target]),
                       log_time=int(tk))
                counts["/tf"] += 1
        if res.scenario.camera_conditions.rendered and image_every:
            from foxglove.channels import CompressedImageChannel

            images = CompressedImageChannel("/camera/image")
            counts["/camera/image"] = 0
            for k, png in _frames(res, image_every):
                tk = int(t_ns[k])
                images.log(m.CompressedImage(
                    timestamp=m.Timestamp(sec=tk // 10**9, nsec=tk % 10**9), frame_id="camera",
                    data=png, format="png"), log_time=tk)
                counts["/camera/image"] += 1
    return counts
