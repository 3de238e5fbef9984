"""The interactive notebook and its design explorer (issue 14).

``examples/interactive.ipynb`` is executed headless by nbclient in a kernel of this very
interpreter, importing the same ``ibvt_ctrl`` as the tests, and what it prints is checked
against direct computations. The explorer's callback is driven programmatically: moving a
control must give what :func:`ibvt_ctrl.simulate` gives with the same options.

nbclient, nbformat, ipykernel and ipywidgets come with the ``[test]`` extra.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.errors import SimulationError
from ibvt_ctrl.kernels import numba_available
from ibvt_ctrl.plotting.interactive import (
    EXPLORER_DEFAULTS,
    EXPLORER_RANGES,
    explore,
    explorer_inputs,
    make_explorer,
)

NOTEBOOK = Path(__file__).resolve().parents[1] / "examples" / "interactive.ipynb"
#: The folder ``ibvt_ctrl`` is imported from here (the checkout, or site-packages).
PACKAGE_PARENT = Path(ib.__file__).resolve().parents[1]


def direct_metrics(scenario=None, controller="adaptive-eso", *, rho=45.0, gamma1=4.0, W=3e-5,
                   layer=3e-6, period_s=0.01, voltage_limit_V=None):
    """What the explorer should compute, built here without its code: the gains replaced
    in the paper's parameters, the period as the scenario's dt, then ``simulate``."""
    sc = ib.paper_scenario() if scenario is None else scenario
    gains = replace(sc.params.gains, rho1=rho, rho2=rho, Gamma1=((gamma1, 0.0), (0.0, gamma1)),
                    W=((W, 0.0), (0.0, W)), sgn_boundary_layer=layer)
    run = sc.replace(params=sc.params.replace(gains=gains), dt=period_s)
    res = ib.simulate(run, controller, engine="sampled",
                      options=ib.ControllerOptions(voltage_limit=voltage_limit_V,
                                                   camera_noise_px=0.0))   # (ideal camera)
    return ib.steady_state_metrics(res)


def assert_same_metrics(got, want):
    for key in ("max_abs_error_px", "rms_error_px"):
        for axis in ("x", "y"):
            assert got[key][axis] == pytest.approx(want[key][axis], rel=1e-12, abs=1e-12), key
    for key in ("max_abs_voltage_V", "max_abs_voltage_ss_V", "voltage_total_variation_V"):
        assert got[key] == pytest.approx(want[key], rel=1e-12, abs=1e-12), key


# --------------------------------------------------------------------------- explore()
def test_explore_is_simulate_with_the_gains_replaced():
    res, metrics = explore(rho=30.0, gamma1=8.0, W=1e-4, boundary_layer_m=1e-6,
                           period_s=0.005, voltage_limit_V=24.0)
    assert res.engine == "sampled" and res.scenario.dt == 0.005
    g = res.scenario.params.gains
    assert (g.rho1, g.rho2, g.Gamma1, g.W, g.sgn_boundary_layer) == (
        30.0, 30.0, ((8.0, 0.0), (0.0, 8.0)), ((1e-4, 0.0), (0.0, 1e-4)), 1e-6)
    assert_same_metrics(metrics, direct_metrics(rho=30.0, gamma1=8.0, W=1e-4, layer=1e-6,
                                                period_s=0.005, voltage_limit_V=24.0))
    if numba_available():
        assert res.info["backend"] == "compiled"      # what makes the sliders fast


def test_explore_keeps_the_scenarios_other_options():
    sc = ib.robot_scenario(t_final=2.0)                  # ±12 V in its controller options
    run, options = explorer_inputs(voltage_limit_V=24.0, scenario=sc)
    # (its camera is ideal: the controller is told so, unless the options tell it a noise)
    assert options == replace(sc.controller_options, voltage_limit=24.0, camera_noise_px=0.0)
    assert run.t_final == 2.0 and run.fov_check and run.params.gains.rho1 == 45.0
    told = sc.replace(controller_options=replace(sc.controller_options, camera_noise_px=0.3))
    assert explorer_inputs(scenario=told)[1].camera_noise_px == 0.3


@pytest.mark.parametrize("kwargs, match", [
    (dict(rho=1000.0), r"rho = 1000.0 rad/s is outside the allowed range \[5, 300\] rad/s"),
    (dict(gamma1=0.0), r"gamma1 = 0.0 1/s is outside the allowed range \[0.5, 50\] 1/s"),
    (dict(W=1.0), r"W = 1.0 s² is outside the allowed range \[1e-07, 0.001\] s²"),
    (dict(boundary_layer_m=0.0), r"boundary_layer_m = 0.0 m is outside the allowed range"),
    (dict(period_s=0.1), r"period_s = 0.1 s is outside the allowed range \[0.001, 0.05\] s"),
    (dict(voltage_limit_V=0.5), r"voltage_limit_V = 0.5 V is outside the allowed range "
                                r"\[1, 1000\] V"),
    (dict(rho="45"), r"explore.rho = '45' is not a real number"),
    (dict(rho=float("nan")), r"explore.rho = nan must be finite"),
    (dict(controller="pid"), r"controller = 'pid' is not one of \['adaptive-eso', "),
    (dict(noise_px=-0.1), r"noise_px = -0.1 px is outside the allowed range \[0, 2\] px"),
    (dict(latency_frames=1.5), r"latency_frames = 1.5 must be an integer in \[0, 8\] frames"),
])
def test_explore_rejects_values_outside_the_ranges(kwargs, match):
    with pytest.raises(ValueError, match=match):
        explore(**kwargs)


def test_explore_with_a_noisy_late_camera_tells_the_controller():
    sc = ib.robot_scenario(t_final=5.0)
    res, metrics = explore(controller="robust-eso", voltage_limit_V=12.0, noise_px=0.5,
                           latency_frames=2, scenario=sc)
    cam = replace(sc.camera_conditions, noise_px=0.5, latency_frames=2)
    opts = replace(sc.controller_options, camera_noise_px=0.5, known_latency_frames=2)
    want = ib.simulate(sc.replace(camera_conditions=cam), "robust-eso", engine="sampled",
                       options=opts)
    assert res.scenario.camera_conditions == cam
    assert_same_metrics(metrics, ib.steady_state_metrics(want))


def test_explore_reports_a_run_that_diverges():
    with pytest.raises(SimulationError, match=r"at t = "):
        explore(rho=EXPLORER_RANGES["rho"].high)


def test_the_explorer_module_does_not_import_ipywidgets():
    code = ("import sys, ibvt_ctrl.plotting.interactive as m; m.explore(period_s=0.02); "
            "print('ipywidgets' in sys.modules)")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(PACKAGE_PARENT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=300, check=True)
    assert out.stdout.strip() == "False"


# --------------------------------------------------------------------------- the widgets
@pytest.fixture
def ui():
    pytest.importorskip("ipywidgets")
    return make_explorer()


def test_explorer_starts_on_the_paper_design(ui):
    assert ui.runs == 1 and ui.last_error is None
    assert ui.last_values == EXPLORER_DEFAULTS
    assert_same_metrics(ui.last_metrics, direct_metrics())
    assert ui.image.value[:8] == b"\x89PNG\r\n\x1a\n"
    ax_img, ax_e, ax_u = ui.figure.axes
    assert (ax_img.get_xlabel(), ax_e.get_xlabel(), ax_u.get_xlabel()) == (
        "x [px] (right)", "t [s]", "t [s]")
    assert "[px]" in ax_e.get_ylabel() and "[V]" in ax_u.get_ylabel()
    assert [t.get_text() for t in ax_e.get_legend().get_texts()][:2] == ["e1 x", "e1 y"]
    title = ui.figure.figure.texts[0].get_text()
    assert title.startswith("adaptive-eso, 10 ms camera, no voltage limit")
    e = ui.last_metrics["max_abs_error_px"]
    assert f"{e['x']:.3g} px (x)" in title and f"{e['x']:.3g} px</b> (x)" in ui.status.value


def test_moving_a_control_reruns_the_compiled_engine(ui):
    runs, png = ui.runs, ui.image.value
    ui.controls["voltage_limit_on"].value = True      # what ticking the box does: 12 V
    assert ui.runs == runs + 1 and ui.last_values["voltage_limit_V"] == 12.0
    limited = direct_metrics(voltage_limit_V=12.0)
    assert_same_metrics(ui.last_metrics, limited)
    assert ui.last_metrics["max_abs_voltage_V"] == pytest.approx(12.0)
    assert ui.image.value != png

    ui.controls["rho"].set_state({"value": 30.0})    # what a slider drag sends from the page
    assert ui.runs == runs + 2
    assert_same_metrics(ui.last_metrics, direct_metrics(rho=30.0, voltage_limit_V=12.0))
    assert ui.last_metrics["max_abs_error_px"]["x"] != limited["max_abs_error_px"]["x"]


def test_update_sets_several_controls_and_reruns_once(ui):
    runs = ui.runs
    ui.update(controller="robust-eso", gamma1=8.0, period_s=0.005, voltage_limit_V=24.0)
    assert ui.runs == runs + 1
    assert ui.controls["period_s"].value == 5.0        # the slider shows milliseconds
    assert_same_metrics(ui.last_metrics, direct_metrics(
        controller="robust-eso", gamma1=8.0, period_s=0.005,
        voltage_limit_V=24.0))
    ui.update(controller="backstepping")
    assert ui.controls["rho"].disabled and ui.controls["W"].disabled
    assert not ui.controls["gamma1"].disabled
    assert ui.last_callback_s < 2.0     # a fraction of a second; loose for a loaded machine


def test_the_camera_sliders_rerun_with_noise_and_latency(ui):
    runs = ui.runs
    ui.update(controller="robust-eso", voltage_limit_V=12.0, noise_px=0.3, latency_frames=1)
    assert ui.runs == runs + 1
    assert ui.controls["noise_px"].value == 0.3 and ui.controls["latency_frames"].value == 1
    sc = ib.paper_scenario()
    _, want = explore(controller="robust-eso", voltage_limit_V=12.0, noise_px=0.3,
                      latency_frames=1, scenario=sc)
    assert_same_metrics(ui.last_metrics, want)


def test_update_rejects_what_a_slider_would_clamp(ui):
    runs, rho = ui.runs, ui.controls["rho"].value
    with pytest.raises(ValueError, match=r"rho = 1000.0 rad/s is outside the allowed range"):
        ui.update(rho=1000.0)
    with pytest.raises(ValueError, match=r"unknown value 'sigma'"):
        ui.update(sigma=0.3)
    assert ui.runs == runs and ui.controls["rho"].value == rho


def test_a_failed_run_is_shown_not_raised(ui):
    ui.update(rho=EXPLORER_RANGES["rho"].high)
    assert ui.last_result is None and ui.last_metrics is None
    assert ui.last_error.split(":")[0] in {"DivergenceError", "SingularInteractionError",
                                           "TargetLostError"}
    assert "run failed" in ui.status.value
    assert ui.figure.figure.texts[0].get_text().startswith("run failed: ")
    ui.update(rho=45.0)                                # and it recovers
    assert ui.last_error is None
    assert_same_metrics(ui.last_metrics, direct_metrics())


# --------------------------------------------------------------------------- the notebook
def test_notebook_is_stored_without_outputs():
    nb = json.loads(NOTEBOOK.read_text(encoding="utf-8"))
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code and all(c["outputs"] == [] and c["execution_count"] is None for c in code)
    assert nb["metadata"]["kernelspec"]["name"] == "python3"


def _stream_text(cell) -> str:
    return "".join(o.get("text", "") for o in cell.outputs if o.output_type == "stream")


def test_notebook_runs_headless():
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    pytest.importorskip("ipykernel")
    pytest.importorskip("ipywidgets")
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import AsyncKernelManager

    nb = nbformat.read(NOTEBOOK, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(
        "import sys, ibvt_ctrl\nprint('kernel:', sys.executable, ibvt_ctrl.__file__)"))
    # No kernel folders: jupyter_client falls back on ipykernel's own spec, which runs this
    # interpreter, whatever "python3" kernels the user or the system have installed.
    km = AsyncKernelManager(kernel_name="python3",
                            kernel_spec_manager=KernelSpecManager(kernel_dirs=[]))
    # The kernel imports the ibvt_ctrl these tests import (a checkout or an installation).
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(PACKAGE_PARENT)] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    # The kernel runs in the notebook's folder, as Jupyter runs it (the checkout's root
    # would put its ibvt_ctrl ahead of PYTHONPATH).
    client = nbclient.NotebookClient(nb, km=km, timeout=300,
                                     resources={"metadata": {"path": str(NOTEBOOK.parent)}})
    client.execute(env=env)            # raises CellExecutionError on an error in a cell

    out = "\n".join(_stream_text(c) for c in nb.cells if c.cell_type == "code")
    kernel = re.search(r"^kernel: (\S+) (\S+)$", out, re.M)
    assert kernel, out
    assert Path(kernel[1]).resolve() == Path(sys.executable).resolve()
    assert Path(kernel[2]).resolve() == Path(ib.__file__).resolve()

    assert "plant -> controller: ['x', 'y', 'Z', 'w1', 'w2', 'tau1', 'tau2']" in out
    assert "controller -> plant: ['u1', 'u2']" in out
    assert "states: 20 = 6 (plant) + 14 (controller)" in out

    line = r"^{} +max \|e1_x\| = +([\d.]+) px, max \|e1_y\| = +([\d.]+) px"
    sampled = re.search(line.format("sampled"), out, re.M)
    pc = re.search(line.format("python-control"), out, re.M)
    assert sampled and pc, out
    want = ib.steady_state_metrics(ib.simulate(ib.paper_scenario(t_final=2.0), "adaptive-eso",
                                               engine="sampled"))["max_abs_error_px"]
    assert float(sampled[1]) == pytest.approx(want["x"], abs=6e-5)
    assert float(sampled[2]) == pytest.approx(want["y"], abs=6e-5)
    # the continuous loop and the 10 ms sampled one agree to a few pixels over 2 s
    assert abs(float(pc[1]) - want["x"]) < 5.0 and abs(float(pc[2]) - want["y"]) < 1.0

    explorer = re.search(r"robust-eso at ±12 V: max \|e1_x\| = ([\d.]+) px, "
                         r"max \|e1_y\| = ([\d.]+) px", out)
    assert explorer, out
    want = direct_metrics(controller="robust-eso", voltage_limit_V=12.0)["max_abs_error_px"]
    assert float(explorer[1]) == pytest.approx(want["x"], abs=6e-5)
    assert float(explorer[2]) == pytest.approx(want["y"], abs=6e-5)
    assert re.search(r"^callback \d+ ms \(simulation \d+ ms\)$", out, re.M), out

    # the tuning cell: its defaults' held-out line is what the analysis gives directly
    import dataclasses

    from ibvt_ctrl.analysis import tuning as tu
    spec = tu.CameraSpec(noise_px=0.5, latency_frames=2)
    quick = dataclasses.replace(tu.TuneProtocol(), grid=((2.0, 0.0), (1.0, 150.0)), seeds=(0,),
                                t_final=30.0, held_out_n=3, held_out_seeds=(101, 102, 103))
    default = tu.scenario_mapping("robust-eso", tu.default_values("robust-eso", spec), spec,
                                  quick)
    d = tu.compare_held_out("robust-eso", {"d": default}, spec, quick, t_final=60.0)["d"]
    held = r"^{} +held out: p95 max \|e\| ([\d.]+) px, RMS voltage departure ([\d.]+) V, lost (\d+)"
    got_d = re.search(held.format("defaults"), out, re.M)
    got_t = re.search(held.format("tuned"), out, re.M)
    assert got_d and got_t, out
    assert float(got_d[1]) == pytest.approx(d.p95_max_error_px, abs=6e-4)
    assert float(got_d[2]) == pytest.approx(d.rms_departure_V, abs=6e-4)
    assert "tuned gains: {'visual_bandwidth_x'" in out

    kinds = [o.output_type for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert "error" not in kinds
    data = [set(o.get("data", {})) for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert any("image/png" in d for d in data)                       # the comparison figure
    assert any("application/vnd.jupyter.widget-view+json" in d for d in data)   # the explorer
