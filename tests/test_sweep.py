"""Sweeps across executors equal the direct batch; progress reporting; bad input."""
import concurrent.futures as cf

import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.sim.batch import BATCH_METRICS, simulate_batch
from ibvt_ctrl.sim.sweep import run_sweep, split_batches, warm_up


@pytest.fixture(scope="module")
def runs():
    base = ib.paper_scenario(t_final=0.5)
    rng = np.random.default_rng(7)  # seeded: the same initial points on every run
    out = [base.replace(s0_px=tuple(rng.uniform([-200, 100], [0, 220]))) for _ in range(4)]
    out.append(base.replace(params=base.params.replace(gains=ib.GainParams(Gamma3=300.0))))
    return out


@pytest.fixture(scope="module")
def direct(runs):
    return simulate_batch(runs, "adaptive-eso")


def assert_same_batch(a, b):
    assert a.status.tolist() == b.status.tolist()
    assert len(a) == len(b) and a.scenarios == b.scenarios  # input order kept
    for k in BATCH_METRICS:
        # (Each run is the same loop kernel whatever the batch size.)
        np.testing.assert_allclose(a.metrics[k], b.metrics[k], rtol=1e-9)
    assert [None if f is None else (f.t, f.signal) for f in a.failures] == \
        [None if f is None else (f.t, f.signal) for f in b.failures]


def test_sweep_with_threads_equals_direct_batch(runs, direct):
    seen = []
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        res = run_sweep(runs, "adaptive-eso", executor=ex, batch_size=2,
                        progress=lambda done, total: seen.append((done, total)))
    assert_same_batch(res, direct)
    assert res.status.tolist() == ["ok"] * 4 + ["diverged"]
    assert res.info["n_batches"] == 3 and res.info["executor"] == "ThreadPoolExecutor"
    assert sorted(seen)[-1] == (5, 5) and len(seen) == 3
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_sweep_with_process_pool_equals_direct_batch(runs, direct):
    with cf.ProcessPoolExecutor(max_workers=2) as ex:
        res = run_sweep(runs, "adaptive-eso", executor=ex)
    assert_same_batch(res, direct)
    assert res.info["n_batches"] == 2  # spread over the two workers


def test_sweep_with_any_submit_and_traces(runs):
    class Serial:
        """An executor whose futures are not concurrent.futures.Future."""

        def submit(self, fn, *args, **kwargs):
            value = fn(*args, **kwargs)
            return type("Done", (), {"result": lambda self: value})()

    res = run_sweep(runs[:3], "backstepping", executor=Serial(), batch_size=1, keep="traces",
                    decimate=5)
    ref = simulate_batch(runs[:3], "backstepping", keep="traces", decimate=5)
    np.testing.assert_allclose(res.states, ref.states, rtol=1e-9)
    assert res.states.shape == (11, 3, 6)


def test_sweep_input_errors(runs):
    with cf.ThreadPoolExecutor(1) as ex:
        with pytest.raises(ValueError, match=r"batch_size = 0 must be None or an integer >= 1"):
            run_sweep(runs, executor=ex, batch_size=0)
        with pytest.raises(ValueError, match=r"scenarios\[1\]\.dt = 0\.005 differs"):
            run_sweep([runs[0], runs[0].replace(dt=0.005)], executor=ex)
    with pytest.raises(ValueError, match=r"executor = 'pool' has no submit\(\)"):
        run_sweep(runs, executor="pool")
    with pytest.raises(ValueError, match=r"progress = 3 must be None or a callable"):
        run_sweep(runs, executor=ex, progress=3)
    assert [list(r) for r in split_batches(5, 2)] == [[0, 1], [2, 3], [4]]


def test_sweep_merges_the_per_run_info_of_its_batches(runs):
    # frames_lost / frames_rejected are per run: merged run by run, in input order, as
    # the direct batch gives them (not the first batch's alone).
    from ibvt_ctrl.sensing import CameraConditions

    lossy = [runs[0].replace(camera_conditions=CameraConditions(drop_prob=0.05 * (s + 1),
                                                                seed=s))
             for s in range(3)] + [runs[1]]
    direct = simulate_batch(lossy, "adaptive-eso")
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        res = run_sweep(lossy, "adaptive-eso", executor=ex, batch_size=3)
    assert res.info["frames_lost"] == direct.info["frames_lost"]
    assert len(set(res.info["frames_lost"])) == 4  # distinct counts: the order is checked
    assert res.info["frames_rejected"] == direct.info["frames_rejected"]
    a, b = simulate_batch(lossy[:1], "adaptive-eso"), simulate_batch(lossy[1:], "adaptive-eso")
    back = ib.BatchResult.concatenate([a, b], order=[3, 0, 1, 2])
    assert back.info["frames_lost"] == direct.info["frames_lost"][1:] + \
        direct.info["frames_lost"][:1]
    assert back.info["jit_s"] == a.info["jit_s"] + b.info["jit_s"]


def test_warm_up_compiles_once_per_process():
    first = warm_up()
    assert first["backend"] == "compiled" and first["parallel"] is False
    assert first["cache"] in ("loaded", "compiled", "in-memory")
    again = warm_up()
    assert again["cache"] == "in-memory" and again["jit_s"] == 0.0
    assert again["pid"] == first["pid"]
    assert warm_up(backend="numpy")["cache"] == "none"
