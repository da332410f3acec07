"""The executors: local processes and a local Ray cluster give the same results, retry failures a
bounded number of times, report what is still missing, and set each worker up once."""

import os
import signal
import sys
from pathlib import Path

import pytest

from worldplan.config import ExecutorConfig
from worldplan.executors import Task, init_ray, worker_pool
from worldplan.models.world_model import ModelFiles

_setup_dir: Path | None = None


def record_setup(directory: str) -> None:
    """Worker setup: leave one file per worker process, so the test can count the setups."""
    global _setup_dir
    _setup_dir = Path(directory)
    (_setup_dir / f"setup-{os.getpid()}").write_text("")


def square(x: int) -> tuple[int, int]:
    return x * x, os.getpid()


def flaky(x: int, marker: str) -> int:
    """Raises on the first attempt (no marker yet), succeeds on the second."""
    path = Path(marker)
    if not path.exists():
        path.write_text("tried")
        raise RuntimeError(f"first attempt at {x}")
    return x


def niceness(x: int) -> int:
    return os.nice(0)


def always_raises(x: int) -> int:
    raise ValueError(f"bad task {x}")


def dies_on(x: int, victim: int) -> int:
    if x == victim:
        os.kill(os.getpid(), signal.SIGKILL)
    return x


def run(cfg: ExecutorConfig, fn, args_list, workers=2, setup=None, setup_args=()):
    messages = []
    tasks = [Task(args, f"task {i} (seed {args[0]})") for i, args in enumerate(args_list)]
    with worker_pool(cfg, workers, setup, setup_args, log=messages.append) as pool:
        outcomes = sorted(pool.map(fn, tasks), key=lambda o: o.index)
    return outcomes, messages


LOCAL = ExecutorConfig(name="local", retries=1)


def test_local_workers_are_set_up_once_each_and_run_every_task(tmp_path):
    outcomes, _ = run(LOCAL, square, [(i,) for i in range(8)], setup=record_setup, setup_args=(str(tmp_path),))
    assert [o.result[0] for o in outcomes] == [i * i for i in range(8)] and all(o.ok for o in outcomes)
    pids = {o.result[1] for o in outcomes}
    setups = {int(p.name.split("-")[1]) for p in tmp_path.glob("setup-*")}
    assert pids <= setups and len(setups) <= 2  # 8 tasks on 2 workers: at most 2 setups


def test_local_a_raising_task_is_retried_and_then_succeeds(tmp_path):
    outcomes, messages = run(LOCAL, flaky, [(7, str(tmp_path / "marker"))])
    assert outcomes[0].ok and outcomes[0].result == 7 and outcomes[0].attempts == 2
    assert any("first attempt at 7" in m and "trying again" in m for m in messages)


def test_local_a_task_that_keeps_raising_is_reported_with_its_seed_and_the_rest_completes():
    cfg = ExecutorConfig(name="local", retries=2)
    outcomes, _ = run(cfg, always_raises, [(i,) for i in range(3)])
    assert all(not o.ok for o in outcomes) and all(o.attempts == 3 for o in outcomes)
    assert "bad task 1" in outcomes[1].error and outcomes[1].task.label == "task 1 (seed 1)"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SIGKILL of a worker")
def test_local_a_task_that_kills_its_worker_is_pinned_and_reported_the_others_complete():
    outcomes, messages = run(LOCAL, dies_on, [(i, 2) for i in range(5)])
    assert [o.ok for o in outcomes] == [True, True, False, True, True]
    assert "task 2 (seed 2)" in outcomes[2].error and "died" in outcomes[2].error
    assert outcomes[2].attempts == 2  # ran alone twice (retries=1), then given up on
    assert [o.result for o in outcomes if o.ok] == [0, 1, 3, 4]


@pytest.mark.slow
def test_a_failing_worker_setup_reports_every_task_and_every_later_map():
    tasks = [Task((1,), "task 1"), Task((2,), "task 2")]
    with worker_pool(LOCAL, 2, always_raises, (0,), log=lambda m: None) as pool:
        for _ in range(2):  # the broken pool is replaced, not reused
            outcomes = list(pool.map(square, tasks))
            assert len(outcomes) == 2 and all(not o.ok and "starting up" in o.error for o in outcomes)


# ---------------------------------------------------------------------------------------------- Ray


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    # The helpers above travel by value: Ray's workers do not import the tests package.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    init_ray(num_cpus=2)
    yield ExecutorConfig(name="ray", retries=1)
    ray.shutdown()


@pytest.mark.slow
def test_ray_sets_actors_up_once_retries_failures_and_reports_what_is_missing(ray_cluster, tmp_path):
    """One pool for every case (actors take seconds to start): setup once per actor, a flaky task
    retried, one that keeps raising reported with its seed, one that kills its actor retried on a
    fresh actor and then reported, while the other tasks complete."""
    messages = []
    with worker_pool(ray_cluster, 2, record_setup, (str(tmp_path),), log=messages.append) as pool:
        def run_on_pool(fn, args_list):
            tasks = [Task(args, f"task {i} (seed {args[0]})") for i, args in enumerate(args_list)]
            return sorted(pool.map(fn, tasks), key=lambda o: o.index)

        outcomes = run_on_pool(square, [(i,) for i in range(6)])
        assert [o.result[0] for o in outcomes] == [i * i for i in range(6)]
        setups = {int(p.name.split("-")[1]) for p in tmp_path.glob("setup-*")}
        assert {o.result[1] for o in outcomes} <= setups and len(setups) <= 2

        # at the caller's priority, not Ray's nice 15, which starved them beside any other busy process
        assert [o.result for o in run_on_pool(niceness, [(0,), (1,)])] == [os.nice(0)] * 2

        [outcome] = run_on_pool(flaky, [(3, str(tmp_path / "marker"))])
        assert outcome.ok and outcome.result == 3 and outcome.attempts == 2

        outcomes = run_on_pool(always_raises, [(5,), (6,)])
        assert [o.ok for o in outcomes] == [False, False] and all(o.attempts == 2 for o in outcomes)
        assert "bad task 5" in outcomes[0].error and "task 0 (seed 5)" in outcomes[0].error

        outcomes = run_on_pool(dies_on, [(i, 1) for i in range(4)])
        assert [o.ok for o in outcomes] == [True, False, True, True]
        assert "died" in outcomes[1].error and "seed 1" in outcomes[1].error and outcomes[1].attempts == 2
    assert any("trying again" in m for m in messages) and any("giving up" in m for m in messages)


@pytest.mark.slow
def test_ray_and_local_collections_are_byte_identical(ray_cluster, tmp_path):
    from worldplan.config import load_config
    from worldplan.data.collector import collect

    settings = ["collect.episodes=3", "collect.max_steps=30"]
    local, remote = tmp_path / "local", tmp_path / "ray"
    assert collect(load_config("tiny", overrides=settings), local, progress=False).complete
    report = collect(load_config("tiny", overrides=[*settings, "executor.name='ray'"]), remote, progress=False)
    assert report.complete and report.written == 3
    files = sorted(p.name for p in local.glob("ep_*.npz"))
    assert files == sorted(p.name for p in remote.glob("ep_*.npz")) and len(files) == 3
    assert all((local / f).read_bytes() == (remote / f).read_bytes() for f in files)


@pytest.mark.slow
def test_ray_and_local_benchmarks_give_the_same_trials(ray_cluster, tiny_checkpoints, tmp_path):
    from worldplan.config import load_config
    from worldplan.evaluation.benchmark import benchmark

    settings = ["env.time_limit=70", "planner.generations=2", "planner.population=4", "planner.horizon=4"]
    keep = ("trial", "seed", "score", "steps", "tiles_visited")
    runs = {}
    for name in ("local", "ray"):
        cfg = load_config("tiny", overrides=[*settings, f"executor.name='{name}'"])
        results, failures = benchmark(cfg, ModelFiles(*tiny_checkpoints), tmp_path / name, 3, "random", 2,
                                      progress=False)
        assert not failures
        runs[name] = [{k: r[k] for k in keep} for r in results]
    assert runs["local"] == runs["ray"] and len(runs["local"]) == 3
