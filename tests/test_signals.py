"""A stopped command ends in one line, never a traceback: Ctrl-C pressed twice, SIGTERM; and a
planner whose plans score NaN or infinity says so instead of choosing among them."""

import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from worldplan.cli import main
from worldplan.files import sha256_file
from worldplan.models.checkpoint import save_model
from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE


def test_plans_that_score_nan_stop_the_agent_in_one_line(tmp_path, capsys):
    torch.manual_seed(0)
    vae, mdrnn = tmp_path / "vae.pt", tmp_path / "mdrnn.pt"
    save_model(vae, ConvVAE(32))
    broken = MDRNN(32, 16, 3)
    with torch.no_grad():
        broken.head.bias[-2:] = float("nan")  # the reward and terminal outputs: every plan scores NaN
    save_model(mdrnn, broken, meta={"vae_sha256": sha256_file(vae)})
    code = main(["play", "--preset", "tiny", "--model", str(tmp_path), "--seed", "3", "--steps", "3",
                 "--no-video", "--out", str(tmp_path / "play"), "--set", "planner.precision='float32'"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "have a fitness that is not finite" in err[-1], err


@pytest.mark.slow
@pytest.mark.parametrize("how", ["ctrl-c twice", "sigterm"])
def test_a_benchmark_stopped_by_a_signal_ends_in_one_line_and_leaves_no_worker(tiny_checkpoints, tmp_path, how):
    model = str(tiny_checkpoints[0].parent)
    out = tmp_path / "run"
    command = [sys.executable, "-m", "worldplan", "benchmark", "--preset", "tiny", "--model", model,
               "--trials", "4", "--workers", "2", "--out", str(out), "--no-progress", "--set", "env.time_limit=400"]
    process = subprocess.Popen(command, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=os.environ | {"SDL_VIDEODRIVER": "dummy"})
    deadline = time.time() + 120
    while not (out / "trials.jsonl").exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(3)  # the workers are driving
    if how == "sigterm":
        os.killpg(process.pid, signal.SIGTERM)
    else:
        os.killpg(process.pid, signal.SIGINT)
        time.sleep(0.1)
        os.killpg(process.pid, signal.SIGINT)  # while the first one's clean-up runs
    _, err = process.communicate(timeout=60)
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("using ")]
    assert process.returncode == (143 if how == "sigterm" else 130), err
    assert len(lines) == 1 and "finished work is kept" in lines[0], err
    assert "Traceback" not in err
    time.sleep(0.5)
    assert subprocess.run(["pgrep", "-f", str(out)], capture_output=True).returncode == 1  # no worker left
