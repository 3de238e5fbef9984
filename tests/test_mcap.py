"""``ibvt-ctrl simulate --mcap`` (``ibvt_ctrl.report.mcap_out``): the MCAP read back with the
``mcap`` reader, both encodings decoded (JSON; Foxglove's protobuf FrameTransforms), and
every message's time and values checked against the result."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.cli import main
from ibvt_ctrl.report.mcap_out import JSON_TOPICS, write_mcap

pytest.importorskip("foxglove")
reader = pytest.importorskip("mcap.reader")
decoder = pytest.importorskip("mcap_protobuf.decoder")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    res = ib.simulate(ib.robot_scenario(2.0, 60.0, t_final=2.0), "robust-eso", "sampled")
    path = tmp_path_factory.mktemp("mcap") / "run.mcap"
    counts = write_mcap(res, path)
    return res, path, counts


def test_every_frame_on_every_topic(run):
    res, path, counts = run
    assert set(counts) == set(JSON_TOPICS) | {"/tf"}
    assert all(n == res.t.size for n in counts.values())


def test_json_channels_read_back_equal_to_the_result(run):
    res, path, _ = run
    pitch = res.scenario.params.camera.pixel_pitch
    with open(path, "rb") as f:
        seen = {}
        for schema, channel, message in reader.make_reader(f).iter_messages(
                topics=list(JSON_TOPICS)):
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            k = seen.setdefault(channel.topic, 0)
            seen[channel.topic] += 1
            assert message.log_time == round(res.t[k] * 1e9)
            data = json.loads(message.data)
            if channel.topic == "/errors":
                assert data["e1_x_px"] == res["e1_x_px"][k]
                assert data["e2_2"] == res["e2_2"][k]
            elif channel.topic == "/voltages":
                assert data["u1"] == res["u1"][k] and data["u2"] == res["u2"][k]
            elif channel.topic == "/image_point":
                assert data["x_px"] == pytest.approx(res["x"][k] / pitch, rel=1e-15, abs=1e-12)
                assert data["y_d_px"] == res.scenario.sd_px[1]
    assert seen == {t: res.t.size for t in JSON_TOPICS}


def test_frame_transforms_decode_to_the_pose_and_the_target(run):
    res, path, _ = run
    q = res.scenario.target.position(res.t)
    with open(path, "rb") as f:
        r = reader.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        k = 0
        for schema, _channel, message, msg in r.iter_decoded_messages(topics=["/tf"]):
            assert schema.encoding == "protobuf" and schema.name == "foxglove.FrameTransforms"
            tfs = {t.child_frame_id: t for t in msg.transforms}
            robot, target = tfs["robot"], tfs["target"]
            assert robot.parent_frame_id == "world" and tfs["camera"].parent_frame_id == "robot"
            assert robot.translation.x == res["px"][k] and robot.translation.y == res["pz"][k]
            yaw = 2.0 * math.atan2(robot.rotation.z, robot.rotation.w)
            assert math.remainder(yaw - (0.5 * math.pi - res["psi"][k]), 2 * math.pi) \
                == pytest.approx(0.0, abs=1e-12)
            assert (target.translation.x, target.translation.y) == (q[k, 0], q[k, 1])
            assert message.log_time == round(res.t[k] * 1e9)
            assert robot.timestamp.seconds * 10**9 + robot.timestamp.nanos == message.log_time
            k += 1
    assert k == res.t.size


def test_an_image_frame_run_has_no_transforms(tmp_path):
    res = ib.simulate(ib.paper_scenario(t_final=0.2), "adaptive-eso", "sampled")
    counts = write_mcap(res, tmp_path / "p.mcap")
    assert "/tf" not in counts and counts["/errors"] == res.t.size
    assert np.isfinite(res["u1"]).all()


def test_cli_writes_it_and_refuses_another_suffix(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('base = "robot"\nt_final = 0.5\n')
    out = tmp_path / "run.mcap"
    assert main(["simulate", "--controller", "robust-eso", "--scenario", str(f),
                 "--mcap", str(out)]) == 0
    assert out.stat().st_size > 0 and "/tf: 51" in capsys.readouterr().out
    assert main(["simulate", "--controller", "robust-eso", "--scenario", str(f),
                 "--mcap", str(tmp_path / "run.bag")]) == 2
    assert "--mcap" in capsys.readouterr().err


def test_a_rendered_run_has_its_frames_as_images(tmp_path):
    import dataclasses

    import cv2

    from ibvt_ctrl.vision import Detector

    sc = ib.robot_scenario(2.0, 40.0, t_final=0.2)
    cam = sc.camera_conditions
    sc = sc.replace(camera_conditions=dataclasses.replace(cam, rendered=True, seed=3))
    res = ib.simulate(sc, "robust-eso", "sampled",
                      options=dataclasses.replace(sc.controller_options, camera_noise_px=0.0))
    counts = write_mcap(res, tmp_path / "r.mcap", image_every=5)
    assert counts["/camera/image"] == len(range(0, res.t.size, 5))
    det = Detector(sc.params.camera)
    pitch = sc.params.camera.pixel_pitch
    with open(tmp_path / "r.mcap", "rb") as f:
        r = reader.make_reader(f, decoder_factories=[decoder.DecoderFactory()])
        n = 0
        for _, _ch, message, msg in r.iter_decoded_messages(topics=["/camera/image"]):
            k = n * 5
            assert msg.format == "png" and message.log_time == round(res.t[k] * 1e9)
            img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_UNCHANGED)
            assert img.shape == tuple(reversed(sc.params.camera.resolution))
            found = det.detect(img)
            # the re-rendered frame shows the target where the run's state puts it (the
            # detector's error on these frames: below 0.2 px; the blur offsets it by
            # |s_dot| T/2 at most, a few px in the saturated start)
            assert found.found
            assert abs(found.point_px[0] - res["x"][k] / pitch) < 5.0
            n += 1
    assert n == counts["/camera/image"]
