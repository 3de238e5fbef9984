"""The rendered camera and the detector (ibvt_ctrl.vision, docs/vision.md).

Reference values: the image of a sphere is the section of its tangent cone by the image
plane (ibvt_ctrl/vision/geometry.py gives the closed forms); the true image point of every
render is the one passed in, so the detector's error is measured against it.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from ibvt_ctrl.params import CameraParams
from ibvt_ctrl.vision import (
    LOST_REASONS,
    Detector,
    DetectorOptions,
    Renderer,
    RenderOptions,
    distort,
    sphere_centre_from_centroid,
    sphere_image,
    undistort,
)
from ibvt_ctrl.vision.render import blur_kernel, occluder_columns

CAM = CameraParams()
LAM = CAM.focal_length_px
H_M = CAM.height


def point_at_depth(Z, x):
    """The image point [px] of the target point at depth Z [m] and column x [px]."""
    return np.array([x, LAM * H_M / Z])


def test_default_options_are_off():
    o = RenderOptions()
    assert (o.exposure_s, o.shot_noise, o.read_noise_e, o.light, o.occluder_width_px,
            o.clutter_blobs, o.distortion_k1) == (0.0, False, 0.0, 1.0, 0.0, 0, 0.0)
    assert not o.noisy


def test_import_does_not_load_opencv():
    code = ("import sys, ibvt_ctrl, ibvt_ctrl.vision, ibvt_ctrl.analysis.detector_errors; "
            "print('cv2' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"


# --------------------------------------------------------------------------- geometry
def test_sphere_image_on_axis_is_a_circle_of_radius_lambda_tan_alpha():
    Z, R = 2.0, 0.02
    ell = sphere_image((0.0, 0.0), Z, R, LAM)
    alpha = np.arcsin(R / Z)
    assert ell["a"] == pytest.approx(LAM * np.tan(alpha), rel=1e-12)
    assert ell["b"] == pytest.approx(LAM * np.tan(alpha), rel=1e-12)
    np.testing.assert_allclose(ell["offset"], 0.0, atol=1e-12)


def test_sphere_image_offset_matches_the_cone_edges():
    # The ellipse spans the angles θ ± α in its radial plane: its centre is the mean of
    # λ tan(θ ± α) (reference: the tangent rays; exact to rounding).
    s, Z, R = point_at_depth(0.25, 120.0), 0.25, 0.02
    ell = sphere_image(s, Z, R, LAM)
    theta = np.arctan(np.hypot(*s) / LAM)
    alpha = np.arcsin(R / (Z * np.sqrt(1 + (np.hypot(*s) / LAM) ** 2)))
    rho = 0.5 * LAM * (np.tan(theta + alpha) + np.tan(theta - alpha))
    assert np.hypot(*ell["centre"]) == pytest.approx(rho, rel=1e-12)
    assert 1.0 < np.hypot(*ell["offset"]) < 1.5           # ~1.3 px at 0.25 m: corrected
    back = sphere_centre_from_centroid(ell["centre"], R, LAM, H_M)
    np.testing.assert_allclose(back, s, atol=1e-6)        # the fixed point converges


def test_undistort_inverts_distort():
    pts = np.random.default_rng(3).uniform(-256, 256, (100, 2))
    for k1 in (-0.5, -0.1, 0.2, 0.5):
        np.testing.assert_allclose(undistort(distort(pts, k1, LAM), k1, LAM), pts, atol=1e-6)


def test_blur_kernel_is_centred():
    kern, half = blur_kernel((7.3, -2.1))
    ii, jj = np.indices(kern.shape)
    assert kern.sum() == pytest.approx(1.0, abs=1e-6)
    assert (kern * jj).sum() - half == pytest.approx(0.0, abs=1e-5)    # float32 rounding
    assert (kern * ii).sum() - half == pytest.approx(0.0, abs=1e-5)


# --------------------------------------------------------------------------- accuracy
def noise_free_errors(depths, n, seed, **render):
    rng = np.random.default_rng(seed)
    renderer = Renderer(CAM, RenderOptions(**render))
    detector = Detector(CAM, distortion_k1=render.get("distortion_k1", 0.0))
    errors = []
    for Z in depths:
        for _ in range(n):
            s = point_at_depth(Z, rng.uniform(-200.0, 200.0)) + [0.0, rng.uniform(-.5, .5)]
            Zt = LAM * H_M / s[1]
            det = detector.detect(renderer.render(s, Zt))
            assert det.found, (Z, s, det)
            errors.append(np.subtract(det.point_px, s))
    return np.array(errors)


def test_noise_free_error_is_far_below_a_pixel_across_image_and_depths():
    # Measured 2026-12-16: max |error| 0.043 px over 0.25–5 m (this seed, 20 per depth);
    # tolerance 0.1 px: the supersampling (4×4) and the 8-bit quantization of the edge
    # leave a few hundredths, a sign or geometry error would give ≥ 1 px.
    errors = noise_free_errors((0.25, 0.5, 1.0, 2.0, 3.0, 5.0), 20, seed=11)
    assert np.abs(errors).max() < 0.1
    assert np.abs(errors.mean(axis=0)).max() < 0.02       # no bias


def test_noise_free_error_with_distortion_is_below_a_tenth_of_a_pixel():
    # k1 = 0.2: the centroid of the distorted blob is not exactly the distorted centre
    # (second order in the blob size); measured max 0.06 px at 1–3 m.
    errors = noise_free_errors((1.0, 2.0, 3.0), 15, seed=12, distortion_k1=0.2)
    assert np.abs(errors).max() < 0.1


def test_sphere_correction_removes_the_perspective_offset():
    s = point_at_depth(0.25, 200.0)
    img = Renderer(CAM).render(s, 0.25)
    raw = Detector(CAM, DetectorOptions(sphere_correction=False)).detect(img)
    fixed = Detector(CAM).detect(img)
    offset = sphere_image(s, 0.25, 0.02, LAM)["offset"]
    np.testing.assert_allclose(np.subtract(raw.point_px, s), offset, atol=0.05)
    np.testing.assert_allclose(fixed.point_px, s, atol=0.05)


def test_blur_lag_is_half_the_exposure_path():
    T, v = 0.01, np.array([800.0, -300.0])
    s = point_at_depth(1.5, -40.0)
    det = Detector(CAM).detect(Renderer(CAM, RenderOptions(exposure_s=T)).render(s, 1.5, v))
    # the blurred centroid is the mid-exposure point; 0.05 px as in the noise-free test
    np.testing.assert_allclose(np.subtract(det.point_px, s), -v * T / 2, atol=0.05)


def test_partial_occlusion_bias_grows_as_visible_fraction_falls_and_then_lost():
    Z = 1.0
    s = point_at_depth(Z, 0.0)
    radius = sphere_image(s, Z, 0.02, LAM)["a"]
    width, period = 60.0, 4.0
    detector = Detector(CAM)
    fractions, biases, lost = [], [], []
    for edge in np.linspace(-radius, radius, 13):   # bar's right edge across the target
        xc = edge - width / 2                        # bar centre [px]
        t = period * (xc + 0.5 * (CAM.resolution[0] + width)) / (CAM.resolution[0] + width)
        img = Renderer(CAM, RenderOptions(occluder_width_px=width,
                                          occluder_period_s=period)).render(s, Z, t=t)
        det = detector.detect(img)
        if det.found:
            fractions.append(det.visible_fraction)
            biases.append(det.point_px[0] - s[0])
        else:
            lost.append(det)
    fractions, biases = np.array(fractions), np.array(biases)
    occluded = [d for d in lost if d.reason == "occluded"]
    assert occluded and all(d.reason in ("occluded", "no blob") for d in lost)  # no blob: all hidden
    assert all(d.visible_fraction < 0.6 for d in occluded)
    assert fractions.min() >= 0.6
    # hidden from the left: the centroid moves right, more as less is visible
    assert np.all(biases[fractions < 0.95] > 0.3)
    order = np.argsort(fractions)
    assert np.all(np.diff(biases[order]) <= 1e-6)


def test_lost_reasons():
    detector = Detector(CAM)
    plain = Renderer(CAM)
    assert detector.detect(plain.render(point_at_depth(1.0, 1000.0), 1.0)).reason == "no blob"
    edge = detector.detect(plain.render(point_at_depth(1.0, 252.0), 1.0))
    assert (edge.found, edge.reason) == (False, "at the border")
    far = Renderer(CAM, RenderOptions(target_radius_m=0.004)).render(point_at_depth(5.0, 0), 5.0)
    assert detector.detect(far).reason == "too small"
    assert set(LOST_REASONS) >= {"no blob", "at the border", "too small", "occluded"}


def test_clutter_prior_picks_the_target():
    o = RenderOptions(clutter_blobs=12, seed=4)
    s = point_at_depth(1.2, 30.0)
    img = Renderer(CAM, o).render(s, 1.2)
    det = Detector(CAM).detect(img, prior_px=s + [3.0, -2.0])
    assert det.found
    np.testing.assert_allclose(det.point_px, s, atol=0.5)  # texture under the rim: < 0.5 px
    far = Detector(CAM).detect(img, prior_px=(-240.0, -240.0))
    assert far.reason in ("outside the gate", "") and far.point_px != det.point_px


def test_target_partly_outside_the_image_is_clipped():
    # close and low: the sphere's image (radius ~40 px) crosses the bottom edge
    s = np.array([0.0, 240.0])
    img = Renderer(CAM).render(s, LAM * H_M / s[1])
    assert img[-1, 256] > 200 and img.shape == (512, 512)
    assert Detector(CAM).detect(img).reason == "at the border"


# --------------------------------------------------------------------------- options
FULL = dict(exposure_s=0.01, shot_noise=True, read_noise_e=20.0, light=0.5,
            occluder_width_px=40.0, clutter_blobs=5, distortion_k1=0.1)


def test_same_seed_same_frames_other_seed_differs():
    s, v = point_at_depth(1.0, 10.0), (300.0, 100.0)
    a = Renderer(CAM, RenderOptions(seed=7, **FULL))
    b = Renderer(CAM, RenderOptions(seed=7, **FULL))
    c = Renderer(CAM, RenderOptions(seed=8, **FULL))
    frames_a = [a.render(s, 1.0, v, t=0.1 * k, k=k).copy() for k in range(3)]
    frames_b = [b.render(s, 1.0, v, t=0.1 * k, k=k).copy() for k in (2, 1, 0)][::-1]
    for fa, fb in zip(frames_a, frames_b):     # frame k depends on (seed, k) only
        np.testing.assert_array_equal(fa, fb)
    assert not np.array_equal(frames_a[0], frames_a[1])
    assert not np.array_equal(frames_a[0], c.render(s, 1.0, v, t=0.0, k=0))


@pytest.mark.parametrize("name", sorted(FULL))
def test_each_option_changes_the_frame(name):
    s, v = point_at_depth(1.0, 10.0), (300.0, 100.0)
    base = Renderer(CAM).render(s, 1.0, v, t=2.0).copy()   # bar at the centre at t = 2 s
    changed = Renderer(CAM, RenderOptions(**{name: FULL[name]})).render(s, 1.0, v, t=2.0)
    assert not np.array_equal(base, changed)


@pytest.mark.parametrize("field, value, match", [
    ("target_radius_m", 0.0, r"RenderOptions\.target_radius_m = 0\.0 must be > 0"),
    ("exposure_s", -1.0, r"RenderOptions\.exposure_s = -1\.0 must be >= 0"),
    ("light", 1.5, r"RenderOptions\.light = 1\.5 must be in \(0\.0, 1\.0\]"),
    ("light", 0.0, r"RenderOptions\.light = 0\.0 must be in \(0\.0, 1\.0\]"),
    ("distortion_k1", 0.9, r"RenderOptions\.distortion_k1 = 0\.9 must be in \[-0\.5, 0\.5\]"),
    ("clutter_blobs", 2.5, r"RenderOptions\.clutter_blobs = 2\.5 must be an integer"),
    ("clutter_blobs", -1, r"RenderOptions\.clutter_blobs = -1 must be an integer >= 0"),
    ("shot_noise", 1, r"RenderOptions\.shot_noise = 1 must be True or False"),
    ("full_well_e", "4000", r"RenderOptions\.full_well_e = '4000' is not a real number"),
    ("target_level", 0.05, r"RenderOptions\.target_level = 0\.05 must be in \(0\.1, 1\.0\]"),
    ("supersample", 32, r"RenderOptions\.supersample = 32 must be in \[1, 16\]"),
])
def test_bad_render_options_raise_naming_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        RenderOptions(**{field: value})


@pytest.mark.parametrize("field, value, match", [
    ("min_visible_fraction", 1.2,
     r"DetectorOptions\.min_visible_fraction = 1\.2 must be in \[0\.0, 1\.0\]"),
    ("threshold", 1.0, r"DetectorOptions\.threshold = 1\.0 must be in \(0\.0, 1\.0\)"),
    ("gate_px", -3, r"DetectorOptions\.gate_px = -3\.0 must be > 0"),
    ("min_area_px", 0.5, r"DetectorOptions\.min_area_px = 0\.5 must be in \[1\.0, inf\)"),
    ("border_px", 1.5, r"DetectorOptions\.border_px = 1\.5 must be an integer"),
])
def test_bad_detector_options_raise_naming_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        DetectorOptions(**{field: value})


def test_bad_render_and_detect_inputs_raise():
    with pytest.raises(ValueError, match=r"depth Z = 0\.01 m .* must exceed the target radius"):
        Renderer(CAM).render((0.0, 50.0), 0.01)
    with pytest.raises(ValueError, match=r"image must be uint8 of shape \(512, 512\)"):
        Detector(CAM).detect(np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match=r"Detector\.distortion_k1 = 2\.0 must be in"):
        Detector(CAM, distortion_k1=2.0)


def test_occluder_columns_cover_the_bar_width():
    cover, j0 = occluder_columns(12.5, 4.0, 2.0, 512)     # mid-period: centred
    assert cover.sum() == pytest.approx(12.5, abs=1e-5)
    assert occluder_columns(12.5, 4.0, 0.0, 512) is None  # just entering: outside


# --------------------------------------------------------------------------- error sweeps
def test_error_statistics_of_a_known_gaussian():
    from ibvt_ctrl.analysis.detector_errors import error_statistics

    rng = np.random.default_rng(5)
    e = rng.normal([0.1, -0.2], [0.3, 0.5], (4000, 2))
    v = rng.normal(0, 100, (4000, 2))
    e[:, 0] += 0.001 * v[:, 0]                       # error correlated with velocity in x
    e[:7] = np.nan                                   # lost frames are left out
    st = error_statistics(e, v)
    assert st["n"] == 3993 and st["found_fraction"] == pytest.approx(3993 / 4000)
    # 4000 samples: standard error of the mean ~0.008 px, of the std ~1.1 %
    np.testing.assert_allclose(st["bias"], [0.1, -0.2], atol=0.04)
    np.testing.assert_allclose(st["std"], [np.hypot(0.3, 0.1), 0.5], rtol=0.05)
    np.testing.assert_allclose(st["kurtosis"], 0.0, atol=0.3)     # SE ~0.08
    assert st["velocity_corr"][0] > 0.2 and abs(st["velocity_corr"][1]) < 0.1
    assert st["quantiles"][0.5] < st["quantiles"][0.99] <= st["max"]


def test_sweeps_small():
    from ibvt_ctrl.analysis import detector_errors as de

    dep = de.depth_sweep(depths_m=(0.5, 4.0), n=10, seed=1)
    assert [s["n"] for s in dep["stats"]] == [10, 10]
    assert max(s["max"] for s in dep["stats"]) < 0.1          # noise-free, as above
    sp = de.speed_sweep(speeds_px_s=(0.0, 1000.0), n=20, seed=2, exposure_s=0.005)
    lag = sp["stats"][1]
    # blur lag −v·T/2 = −2.5 px at most: error strongly anti-correlated with velocity
    assert np.all(lag["velocity_corr"] < -0.9)
    assert sp["stats"][0]["max"] < 0.1
    li = de.light_sweep(lights=(1.0, 0.25), n=20, seed=3)
    hi, lo = li["stats"]
    assert hi["found_fraction"] == 1.0 and np.all(lo["std"] > hi["std"])  # darker: noisier
