import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from worldplan.config import ConfigError, load_config
from worldplan.data.collector import MANIFEST, collect, plan_episodes, run_episode_task
from worldplan.data.dataset import Dataset
from worldplan.data.episode import load_episode

EPISODES = 6
SETTINGS = [f"collect.episodes={EPISODES}", "collect.max_steps=40", "collect.workers=2"]


def tiny(*extra):
    return load_config("tiny", overrides=[*SETTINGS, *extra])


def files(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.glob("ep_*.npz"))}


def manifest_indices(directory: Path) -> list[int]:
    return [json.loads(line)["index"] for line in (directory / MANIFEST).read_text().splitlines()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One uninterrupted run that the other runs must reproduce byte for byte."""
    out = tmp_path_factory.mktemp("reference")
    report = collect(tiny(), out, progress=False)
    assert report.complete and report.written == EPISODES
    return out


def assert_complete_and_identical(out: Path, reference: Path):
    assert files(out) == files(reference)
    assert sorted(manifest_indices(out)) == list(range(EPISODES))  # each episode listed once
    assert not list(out.glob(".tmp-*"))
    assert len(Dataset([out])) == EPISODES


@pytest.mark.slow
def test_same_seeds_give_byte_identical_episodes_on_any_number_of_workers(tmp_path, reference):
    report = collect(tiny("collect.workers=1"), tmp_path, progress=False)
    assert report.complete
    assert_complete_and_identical(tmp_path, reference)
    assert {e.meta["policy"] for e in Dataset([tmp_path])} <= {"expert", "noisy_expert", "brownian", "passive"}


def test_mixed_mode_draws_policies_and_starts_from_the_proportions():
    cfg = load_config("tiny", overrides=["collect.episodes=2000", "collect.mix={expert=3, brownian=1}",
                                         "collect.start_mix={corner=1, random=1}"])
    tasks = plan_episodes(cfg)
    experts = sum(t.policy == "expert" for t in tasks) / len(tasks)
    corners = sum(t.start == "corner" for t in tasks) / len(tasks)
    assert {t.policy for t in tasks} == {"expert", "brownian"}
    assert 0.72 < experts < 0.78 and 0.46 < corners < 0.54
    # episode i does not depend on how many episodes the dataset has
    assert plan_episodes(load_config("tiny", overrides=["collect.episodes=10"])) == \
        plan_episodes(load_config("tiny", overrides=["collect.episodes=20"]))[:10]


@pytest.mark.slow
def test_growing_a_dataset_keeps_what_is_there(tmp_path, reference):
    collect(tiny("collect.episodes=3"), tmp_path, progress=False)
    before = files(tmp_path)
    report = collect(tiny(), tmp_path, progress=False)
    assert report.present_before == 3 and report.written == EPISODES - 3
    assert {k: v for k, v in files(tmp_path).items() if k in before} == before
    assert_complete_and_identical(tmp_path, reference)
    again = collect(tiny(), tmp_path, progress=False)  # nothing left to do
    assert again.written == 0 and again.complete


def _collect_process(out: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "worldplan", "collect", "--preset", "tiny", "--out", str(out),
           "--no-progress", *[arg for s in SETTINGS for arg in ("--set", s)]]
    env = os.environ | {"PYTHONFAULTHANDLER": "1"}  # SIGABRT then prints every thread's stack
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)


def _output_or_stacks(proc: subprocess.Popen, timeout: float) -> str:
    """The collector's output; if it hangs, fail with the stack of each of its threads."""
    try:
        return proc.communicate(timeout=timeout)[0]
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        raise AssertionError(f"collector still running after {timeout} s:\n{proc.communicate()[0]}") from None


def _children(pid: int) -> list[int]:
    kids = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids += [int(k) for k in (task / "children").read_text().split()]
    return kids


def _is_pool_worker(pid: int) -> bool:
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace")
    except FileNotFoundError:
        return False
    return "spawn_main" in cmdline and "resource_tracker" not in cmdline


def _wait_for(condition, proc=None, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not condition():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"collector exited early ({proc.returncode}): {proc.stdout.read()}")
        if time.monotonic() > deadline:
            raise TimeoutError("condition not met")
        time.sleep(0.05)


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("when", ["during start-up", "after the first episode"])
def test_sigkill_of_the_parent_then_rerun_gives_exactly_n_episodes(tmp_path, reference, when):
    proc = _collect_process(tmp_path)
    if when == "during start-up":
        _wait_for(lambda: any(_is_pool_worker(p) for p in _children(proc.pid)), proc)
    else:
        _wait_for(lambda: any(tmp_path.glob("ep_*.npz")), proc)
    workers = [p for p in _children(proc.pid) if _is_pool_worker(p)]
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    _wait_for(lambda: not any(_alive(p) for p in workers), timeout=10)  # workers die with the parent
    assert len(files(tmp_path)) < EPISODES
    report = collect(tiny(), tmp_path, progress=False)
    assert report.complete
    assert_complete_and_identical(tmp_path, reference)


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkill_of_a_worker_is_reported_and_its_episode_made_again(tmp_path, reference):
    proc = _collect_process(tmp_path)
    _wait_for(lambda: any(tmp_path.glob("ep_*.npz")), proc)
    victim = next(p for p in _children(proc.pid) if _is_pool_worker(p))
    os.kill(victim, signal.SIGKILL)
    output = _output_or_stacks(proc, timeout=120)
    assert "worker process died while running episode" in output and "seed" in output
    assert proc.returncode == 0, output  # the lost episodes were run again on a fresh pool
    assert_complete_and_identical(tmp_path, reference)


def raise_on_episode_1(task):
    if task.index == 1:
        raise RuntimeError("simulated crash")
    return run_episode_task(task)


def kill_worker_on_episode_2(task):
    if task.index == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    return run_episode_task(task)


@pytest.mark.slow
def test_a_failing_episode_is_reported_with_its_seed_and_the_rest_is_kept(tmp_path, reference):
    report = collect(tiny(), tmp_path, progress=False, run_task=raise_on_episode_1)
    assert not report.complete
    [(task, message)] = report.failures
    assert task.index == 1 and task.seed == 1 and "simulated crash" in message
    assert len(files(tmp_path)) == EPISODES - 1
    assert collect(tiny(), tmp_path, progress=False).complete  # the rerun fills the gap
    assert_complete_and_identical(tmp_path, reference)


@pytest.mark.slow
def test_a_worker_that_always_dies_is_given_up_on_with_its_seed(tmp_path):
    report = collect(tiny(), tmp_path, progress=False, run_task=kill_worker_on_episode_2)
    assert [t.index for t, _ in report.failures] == [2]
    assert "worker process died" in report.failures[0][1] and "seed 2" in report.failures[0][1]
    assert sorted(manifest_indices(tmp_path)) == [0, 1, 3, 4, 5]


@pytest.mark.slow
def test_leftovers_are_cleaned_and_damaged_files_set_aside(tmp_path, reference):
    collect(tiny(), tmp_path, progress=False)
    (tmp_path / MANIFEST).unlink()  # lost manifest: rebuilt from the files
    (tmp_path / ".tmp-ep_000009.npz.123").write_bytes(b"partial")  # a killed writer's leftover
    damaged = tmp_path / "ep_000003.npz"
    damaged.write_bytes(damaged.read_bytes()[:500])
    report = collect(tiny(), tmp_path, progress=False)
    assert report.set_aside == ["ep_000003.npz"] and report.written == 1
    assert (tmp_path / "ep_000003.npz.bad").exists()  # kept, never deleted
    assert_complete_and_identical(tmp_path, reference)
    load_episode(damaged)


@pytest.mark.slow
def test_resuming_with_other_settings_is_refused(tmp_path):
    collect(tiny("collect.episodes=1"), tmp_path, progress=False)
    with pytest.raises(ConfigError, match="collect.max_steps"):
        collect(tiny("collect.episodes=1", "collect.max_steps=41"), tmp_path, progress=False)
    written = load_config(config_file=tmp_path / "config.toml")
    assert written.collect.max_steps == 40  # the resolved config is in the dataset directory
