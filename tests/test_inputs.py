"""Inputs that would exhaust the machine, and bad inputs anywhere (issue 27).

A run's size is known before it starts (``ibvt_ctrl/sim/budget.py``); beyond the limits it
is refused in one line naming the keys and the size. Property tests (hypothesis, seeded by
the ``ci`` profile of conftest.py) draw scenario files, study files and CLI arguments with
bad values: every one either runs (on a short horizon) or is refused with one line naming
a key; never a traceback, never an allocation beyond the limit.
"""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ibvt_ctrl as ib
from ibvt_ctrl.cli import main
from ibvt_ctrl.config import scenario_from_mapping, study_from_mapping
from ibvt_ctrl.errors import IbvtError
from ibvt_ctrl.sim.budget import (
    MAX_FRAMES_PER_RUN,
    MEMORY_LIMIT_ENV,
    check_size,
    memory_limit_bytes,
    run_size,
)


# --------------------------------------------------------------------------- the limits
def test_the_size_of_a_run_is_the_arrays_the_batch_allocates():
    # The per-run bytes of simulate_batch's chunking (states, outputs, measured and 9
    # bookkeeping columns per frame; 8 columns on the half-step input grid).
    n, n_sub, nx, n_out = 2000, 10, 6, 17
    size = run_size(20.0, 0.01, n_sub, nx, n_out)
    assert (size.frames, size.substeps) == (n, n * n_sub)
    assert size.run_bytes == (n + 1) * (nx + n_out + 3 + 9) * 8 + (2 * n * n_sub + 1) * 8 * 8
    kept = run_size(20.0, 0.01, n_sub, nx, n_out, held_runs=8, kept_rows=201, n_runs=1000)
    assert kept.total_bytes == 8 * size.run_bytes + 201 * 1000 * (nx + n_out + 3) * 8


@pytest.mark.parametrize("changes, message", [
    (dict(dt=1e-9), r"^t_final / dt = 2e\+10 frames per run; at most 1e\+08: raise dt or "
                    r"shorten t_final$"),
    (dict(t_final=1e9), r"^t_final / dt = 1e\+11 frames per run"),
    (dict(t_final=3e5), r"^t_final / dt = 3e\+07 frames per run, .* GiB of traces and inputs "
                        r"per run(| \+ .* GiB of kept traces); at most 1 GiB "
                        r"\(IBVT_CTRL_MEMORY_LIMIT_GB or half this machine's memory\): raise dt "
                        r"or shorten t_final"),
])
@pytest.mark.parametrize("engine", ["sampled", "python-control", "batch"])
def test_a_run_beyond_the_limits_is_refused_before_the_work(monkeypatch, changes, message,
                                                            engine):
    monkeypatch.setenv(MEMORY_LIMIT_ENV, "1")
    sc = ib.paper_scenario(**changes)
    if engine == "python-control":
        message = message.replace(r"^t_final / dt", r"^t_final / dt \(and dt / input_step\)")
    with pytest.raises(ValueError, match=message):
        ib.simulate(sc, "adaptive-eso", engine)


def test_a_batch_keeping_traces_is_told_to_keep_metrics_only(monkeypatch):
    monkeypatch.setenv(MEMORY_LIMIT_ENV, "1")
    runs = [ib.paper_scenario(t_final=600.0)] * 200
    with pytest.raises(ValueError, match=r"× \d+ runs at once \(inputs × 1\) \+ .* GiB of kept "
                                         r"traces; at most 1 GiB .* or keep metrics only \(or "
                                         r"decimate\)"):
        ib.simulate_batch(runs, "adaptive-eso", keep="traces")
    # a sweep refuses before it sends a batch to a worker
    with pytest.raises(ValueError, match=r"kept traces; at most 1 GiB"):
        ib.run_sweep(runs, "adaptive-eso", keep="traces", executor=_NoExecutor())


class _NoExecutor:
    def submit(self, *args, **kwargs):       # pragma: no cover - must not be reached
        raise AssertionError("the sweep sent work before checking its size")


def test_the_memory_limit_is_half_the_machine_or_the_environment(monkeypatch):
    monkeypatch.delenv(MEMORY_LIMIT_ENV, raising=False)
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    assert memory_limit_bytes() == total // 2
    monkeypatch.setenv(MEMORY_LIMIT_ENV, "0.5")
    assert memory_limit_bytes() == 2**29
    for bad in ("-1", "lots", "inf"):
        monkeypatch.setenv(MEMORY_LIMIT_ENV, bad)
        with pytest.raises(ValueError, match=rf"IBVT_CTRL_MEMORY_LIMIT_GB = '{bad}' must be a "
                                             rf"number of GiB > 0"):
            memory_limit_bytes()


def test_the_frame_limit_allows_the_longest_studies():
    check_size(run_size(600.0, 0.01, 10, 9, 21))          # the robot scenario's ten minutes
    assert MAX_FRAMES_PER_RUN >= 600.0 / 0.01 * 100


@pytest.mark.parametrize("text, message", [
    ('base = "paper"\ndt = 1e-9\n', r"t_final / dt = 2e\+10 frames per run"),
    ('base = "paper"\nt_final = 1e9\n', r"t_final / dt = 1e\+11 frames per run"),
    ('base = "paper"\n[camera_conditions]\nseed = -3\n',
     r"camera_conditions\.seed = -3 must be an integer >= 0"),
    ('base = "robot"\nt_final = 1.0\n[controller.gate]\nmax_rejects = 0\n',
     r"controller\.gate\.max_rejects = 0 must be an integer >= 1"),
    ('base = "paper"\n[gains]\nsigma = -1.0\n', r"gains\.sigma = -1\.0 must be > 0"),
])
def test_the_cli_refuses_in_one_line_naming_the_key(tmp_path, capsys, text, message):
    path = tmp_path / "s.toml"
    path.write_text(text)
    assert main(["simulate", "--controller", "adaptive-eso", "--scenario", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ibvt-ctrl: error: ")
    assert __import__("re").search(message, err[0]), err[0]


# --------------------------------------------------------------------------- properties
#: Keys a scenario file may set (all bases), each with values a user might type by mistake.
_NUMBERS = st.one_of(st.sampled_from([0.0, -1.0, 1e-9, 1e9, 1e300, 0.5, 2.0, 20.0, 600.0,
                                      math.nan, math.inf, -math.inf]),
                     st.integers(-3, 10**12), st.floats(-1e6, 1e6, allow_nan=False))
_VALUES = st.one_of(_NUMBERS, st.booleans(), st.text(max_size=6),
                    st.lists(st.one_of(st.floats(-1e3, 1e3), st.integers(-5, 5)), max_size=5),
                    st.dictionaries(st.text(max_size=4), st.integers(), max_size=1))
_TOP = ("t_final", "dt", "s0_px", "sd_px", "d_reading", "w0", "tau0", "steady_state_from",
        "fov_check", "name", "distance", "x0_px", "step_times", "not_a_key")
_SECTIONS = {
    "camera": ("focal_length", "pixel_pitch", "resolution", "height"),
    "gains": ("rho1", "rho2", "sigma", "Gamma1", "derivative_filter_tc"),
    "motor": ("R", "K1", "K2"),
    "robot": ("coriolis_coeff", "r", "b"),
    "camera_conditions": ("seed", "noise_px", "noise", "latency_frames", "drop_prob", "jitter",
                          "onset_s", "outlier_prob", "quantize", "occlusions", "rendered"),
    "controller": ("voltage_limit", "measurement", "known_latency_frames", "derivative",
                   "eso_form", "period"),
    "controller.robust": ("visual_bandwidth", "leakage", "delta_max"),
    "controller.gate": ("max_rejects", "gate_px"),
    "controller.kalman": ("q_theta", "pixel_noise_px", "model"),
}


@st.composite
def scenario_files(draw):
    data = {"base": draw(st.sampled_from(["paper", "robot", "maneuver", "still", "world-line",
                                          "mars"]))}
    for _ in range(draw(st.integers(1, 4))):
        if draw(st.booleans()):
            data[draw(st.sampled_from(_TOP))] = draw(_VALUES)
        else:
            section = draw(st.sampled_from(sorted(_SECTIONS)))
            key = draw(st.sampled_from(_SECTIONS[section]))
            table = data
            for part in section.split("."):
                table = table.setdefault(part, {}) if isinstance(table.get(part, {}), dict) \
                    else {}
            table[key] = draw(_VALUES)
    return data


def _names(data, prefix=""):
    """Every key of a (nested) mapping as the file names it: ``a``, ``a.b``, ``a.b.c``."""
    out = set()
    for k, v in data.items():
        out.add(prefix + str(k))
        if isinstance(v, dict):
            out |= _names(v, prefix + str(k) + ".")
    return out


def _one_line_naming_a_key(exc: Exception, data: dict, source: str, extra=()) -> None:
    msg = str(exc)
    assert "\n" not in msg, msg
    assert msg.startswith(source), msg
    names = _names(data) | set(extra)
    assert any(n in msg for n in names) or "t_final / dt" in msg, (msg, data)


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(scenario_files())
def test_every_scenario_file_runs_or_is_refused_in_one_line(data):
    source = "h.toml"
    old = os.environ.get(MEMORY_LIMIT_ENV)
    os.environ[MEMORY_LIMIT_ENV] = "1"
    try:
        try:
            sc = scenario_from_mapping(data, source=source)
        except ValueError as exc:
            _one_line_naming_a_key(exc, data, source)
            return
        controller = "robust-eso" if data["base"] == "robot" else "adaptive-eso"
        # The file's own horizon is never allocated beyond the limit: refused first.
        try:
            check_size(run_size(sc.t_final, sc.dt, max(1, math.ceil(sc.dt / 1e-3 - 1e-9)),
                                9, 21))
        except ValueError as exc:
            with pytest.raises(ValueError, match=r"^t_final / dt"):
                ib.simulate(sc, controller, "sampled")
            assert "\n" not in str(exc)
            return
        short = sc.replace(t_final=min(sc.t_final, 0.2), steady_state_from=None)
        try:
            res = ib.simulate(short, controller, "sampled")
            assert np.isfinite(res.signals["u1"]).all()
        except IbvtError as exc:            # target lost, divergence: said in one line
            assert "\n" not in str(exc).strip() or "state" in str(exc), str(exc)
        except ValueError as exc:           # a run-time check (e.g. options vs the scenario)
            assert "\n" not in str(exc), str(exc)
    finally:
        if old is None:
            os.environ.pop(MEMORY_LIMIT_ENV, None)
        else:
            os.environ[MEMORY_LIMIT_ENV] = old


@st.composite
def study_files(draw):
    params = draw(st.lists(st.sampled_from(["gains.rho1", "camera_conditions.noise_px",
                                            "distance", "t_final", "x0_px", "gains.nope",
                                            "controller.voltage_limit", "nope"]),
                           min_size=1, max_size=2))
    return {"study": {"name": draw(st.sampled_from(["s", "bad name", ""])),
                      "controllers": draw(st.sampled_from([["robust-eso"], ["nope"], []]))},
            "scenario": {"base": draw(st.sampled_from(["paper", "robot"])), "t_final": 1.0},
            "sweep": {"parameters": params,
                      "values": draw(st.lists(_VALUES, min_size=0, max_size=3))}}


@settings(max_examples=100, deadline=None)
@given(study_files())
def test_every_study_file_loads_or_is_refused_in_one_line(data):
    try:
        spec = study_from_mapping(data, source="s.toml")
    except ValueError as exc:       # (a sweep point's error names the swept key)
        _one_line_naming_a_key(exc, data, "s.toml", extra=data["sweep"]["parameters"])
        return
    for v in spec.values:                   # every sweep point is a scenario
        assert spec.scenario_for(v).t_final > 0


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(controller=st.sampled_from(["adaptive-eso", "robust-eso", "kalman-vse", "nope"]),
       engine=st.sampled_from(["sampled", "batch", "python-control", "nope"]),
       backend=st.sampled_from([None, "compiled", "numpy", "reference", "nope"]))
def test_the_cli_simulate_arguments_run_or_exit_2(tmp_path_factory, controller, engine,
                                                  backend):
    path = tmp_path_factory.mktemp("cli") / "s.toml"
    path.write_text('base = "paper"\nt_final = 0.05\n')
    argv = ["simulate", "--controller", controller, "--scenario", str(path), "--engine", engine]
    if backend is not None:
        argv += ["--backend", backend]
    try:
        code = main(argv)
    except SystemExit as exc:               # argparse: a choice not among the allowed
        assert exc.code == 2
        return
    assert code in (0, 1, 2)



def test_runs_on_the_same_signals_count_their_inputs_once(monkeypatch):
    # Four 600 s robot runs share one copy of their inputs (73 MiB), each holding ~17 MiB of
    # traces: about 141 MiB in all, within 0.3 GiB (counted once per run it would not be).
    monkeypatch.setenv(MEMORY_LIMIT_ENV, "0.3")
    one = run_size(600.0, 0.01, 10, 9, 17)
    assert one.input_bytes > 70 * 2**20 and one.trace_bytes < 20 * 2**20
    check_size(run_size(600.0, 0.01, 10, 9, 17, held_runs=4, input_copies=1))
    with pytest.raises(ValueError, match=r"× 4 runs at once \(inputs × 4\)"):
        check_size(run_size(600.0, 0.01, 10, 9, 17, held_runs=4))


def test_an_overflowing_size_is_refused_in_one_line():
    sc = ib.paper_scenario(t_final=1e300, dt=1e-300)
    with pytest.raises(ValueError, match=r"^t_final / dt = inf frames per run; at most 1e\+08"):
        ib.simulate(sc, "adaptive-eso", "sampled")


def test_matrix_keys_of_a_file_are_lists_of_lists():
    sc = scenario_from_mapping({"gains": {"Gamma1": [[5.0, 0.0], [0.0, 5.0]]}})
    np.testing.assert_array_equal(sc.params.gains.matrix("Gamma1"), 5.0 * np.eye(2))
    with pytest.raises(ValueError, match=r"gains\.Gamma1 = \[\['a'\]\] must be a number or a "
                                         r"list of lists of numbers"):
        scenario_from_mapping({"gains": {"Gamma1": [["a"]]}})


def test_a_quick_study_shortens_a_swept_horizon():
    spec = study_from_mapping({"study": {"name": "h", "quick_t_final": 5.0},
                               "sweep": {"parameters": ["t_final"], "values": [2.0, 10.0]}})
    assert [spec.scenario_for(v, quick=True).t_final for v in spec.values] == [2.0, 5.0]
