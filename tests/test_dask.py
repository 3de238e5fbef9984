"""run_sweep on a real dask.distributed LocalCluster: two worker processes on loopback.

The sweep's results must equal the serial batch bit for bit: each run is the same
compiled serial loop (``threads=1`` on both sides; the workers load the machine code the
test process compiled, from the same numba disk cache), given the same inputs (a run's
inputs depend on its own scenario only, the camera draws on its seed), on the same CPU.
Nothing here is timed (benchmarks/bench_dask.py measures the costs).
"""
import time

import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.sensing import CameraConditions
from ibvt_ctrl.sim.batch import BATCH_METRICS, simulate_batch
from ibvt_ctrl.sim.sweep import _completed, run_sweep, warm_up

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def cluster():
    # This process compiles (or loads) the serial loop first and so fills numba's disk
    # cache, which the workers of one machine share: they load it instead of compiling.
    warm_up()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        yield cluster


@pytest.fixture(scope="module")
def client(cluster):
    with distributed.Client(cluster) as client:
        client.wait_for_workers(2, timeout=120)
        yield client


@pytest.fixture(scope="module")
def runs():
    """Eight 2 s runs: seeded initial points, noisy and lossy cameras with their seeds, a
    plant the model does not match, and one that diverges (Γ3 = 300)."""
    base = ib.paper_scenario(t_final=2.0)
    rng = np.random.default_rng(20261214)  # seeded: the same runs every time
    out = [base.replace(s0_px=tuple(rng.uniform([-200, 100], [0, 220]))) for _ in range(3)]
    out += [base.replace(camera_conditions=CameraConditions(noise_px=0.5, seed=s,
                                                            drop_prob=0.1,
                                                            latency_frames=s % 2))
            for s in range(3)]
    p = base.params
    out.append(base.replace(params=p.replace(robot=ib.RobotParams(coriolis_coeff=1.2e-3)),
                            model_params=base.controller_params))
    out.append(base.replace(params=p.replace(gains=ib.GainParams(Gamma3=300.0))))
    return out


@pytest.fixture(scope="module")
def serial(runs):
    return simulate_batch(runs, "adaptive-eso", threads=1)


def assert_identical(a, b):
    assert a.scenarios == b.scenarios  # input order kept
    assert a.status.tolist() == b.status.tolist()
    for k in BATCH_METRICS:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=k)
    assert [None if f is None else (f.t, f.signal, f.condition) for f in a.failures] == \
        [None if f is None else (f.t, f.signal, f.condition) for f in b.failures]
    assert a.info["frames_lost"] == b.info["frames_lost"]


def test_warm_up_on_every_worker_loads_the_shared_cache(client):
    first = client.run(warm_up)
    assert len(first) == 2
    pids = {w["pid"] for w in first.values()}
    assert len(pids) == 2 and all(isinstance(p, int) for p in pids)  # two processes
    for address, w in first.items():
        # The test process filled the cache (fixture), so a worker loads the loop; but the
        # first process after a cold compile may recompile it once (numba files the cache
        # entry against the callee it was built with, docs/performance.md: seen in CI, a
        # fresh install, 2 s), so "compiled" is allowed. What warm_up guarantees is below:
        # afterwards every worker has the loop in memory.
        assert w["cache"] in ("loaded", "compiled", "in-memory"), (address, w)
        assert w["backend"] == "compiled" and w["parallel"] is False
    again = client.run(warm_up)
    assert all(w["cache"] == "in-memory" and w["jit_s"] == 0.0 for w in again.values())


def test_sweep_on_client_executor_equals_serial_batch(client, runs, serial):
    seen = []
    res = run_sweep(runs, "adaptive-eso", executor=client.get_executor(), batch_size=3,
                    progress=lambda done, total: seen.append((done, total)))
    assert_identical(res, serial)
    assert res.status.tolist() == ["ok"] * 7 + ["diverged"]
    assert res.info["n_batches"] == 3 and res.info["executor"] == "ClientExecutor"
    # The workers do not send the scenarios back: the result holds the caller's own.
    assert all(a is b for a, b in zip(res.scenarios, runs))
    done = [d for d, _ in seen]
    assert len(seen) == 3 and all(t == 8 for _, t in seen) and done[-1] == 8
    assert done == sorted(done) and len(set(done)) == 3
    assert {b - a for a, b in zip([0] + done, done)} <= {2, 3}  # one batch at a time


def test_sweep_on_the_client_itself_spreads_over_its_worker_threads(client, runs, serial):
    seen = []
    res = run_sweep(runs, "adaptive-eso", executor=client,
                    progress=lambda done, total: seen.append((done, total)))
    assert_identical(res, serial)
    # Default batch size: 8 runs over the cluster's 2 worker threads.
    assert res.info["batch_size"] == 4 and res.info["n_batches"] == 2
    assert res.info["executor"] == "Client"
    assert seen == [(4, 8), (8, 8)]


def test_sweep_with_traces_on_dask_equals_serial(client, runs):
    res = run_sweep(runs[:4], "backstepping", executor=client, batch_size=1,
                    keep="traces", decimate=20)
    ref = simulate_batch(runs[:4], "backstepping", threads=1, keep="traces", decimate=20)
    np.testing.assert_array_equal(res.states, ref.states)
    np.testing.assert_array_equal(res.outputs, ref.outputs)
    assert res.states.shape == (11, 4, 6)


@pytest.mark.parametrize("kind", ["client", "executor"])
def test_batches_are_reported_as_they_finish(client, kind):
    # The helper run_sweep collects with: the first submitted task finishes last.
    submit = client.get_executor(pure=False).submit if kind == "executor" else (
        lambda fn, *a: client.submit(fn, *a, pure=False))
    slow = submit(time.sleep, 1.5)
    fast = submit(time.sleep, 0.05)
    assert [f is fast for f in _completed([slow, fast], client)] == [True, False]


def test_a_failing_batch_raises_in_the_caller(client, runs):
    with pytest.raises(ValueError, match="no-such-law"):
        run_sweep(runs[:2], "no-such-law", executor=client.get_executor(), batch_size=1)


def test_a_closed_client_is_refused(cluster, runs):
    other = distributed.Client(cluster)
    executor = other.get_executor()
    other.close()
    for ex in (other, executor):
        with pytest.raises(ValueError, match=r"its dask client is 'closed', not running"):
            run_sweep(runs, executor=ex)
