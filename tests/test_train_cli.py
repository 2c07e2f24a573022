"""`hppo-uav train` and `hppo-uav evaluate`: files written, resume, signals, and refusals."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from hppo_uav.cli import main

TINY = ["--set", "num_envs=8", "--set", "num_steps=32", "--set", "low.hidden=[32,32]", "--set",
        "high.hidden=[16,16]", "--set", "checkpoint_every=1", "--quiet"]


def test_train_writes_run_then_evaluate_json(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--algo", "hppo", "--steps", "512", "--seed", "1", "--out", str(out), *TINY]) == 0
    for name in ("config.json", "metrics.csv", "checkpoint.safetensors", "checkpoint.json", "policy.safetensors",
                 "policy.json"):
        assert (out / name).is_file(), name
    assert any((out / "tb").iterdir()), "TensorBoard events written"
    header = (out / "metrics.csv").read_text().splitlines()[0].split(",")
    for key in ("charts/episodic_return", "charts/SPS", "losses/value_loss", "losses/policy_loss", "losses/entropy",
                "losses/approx_kl", "losses/clipfrac", "losses/explained_variance", "charts/success_rate",
                "events/collision", "losses_high/value_loss"):
        assert key in header, key
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["algo"] == "hppo" and cfg["seed"] == 1 and cfg["num_envs"] == 8
    capsys.readouterr()
    assert main(["evaluate", str(out), "--episodes", "5", "--json", "--png", str(tmp_path / "f.png")]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["episodes"] == 5 and sum(res["events"].values()) == 5
    assert res["decision_us_per_step"] > 0 and res["decision_ms_per_episode"] > 0
    assert (tmp_path / "f.png").is_file()
    # The checkpoint file evaluates too.
    assert main(["evaluate", str(out / "checkpoint.safetensors"), "--episodes", "2", "--json"]) == 0


def test_train_refuses_to_overwrite_and_bad_settings(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "--algo", "ppo", "--steps", "256", "--out", str(out), *TINY]) == 0
    before = (out / "policy.safetensors").read_bytes()
    assert main(["train", "--algo", "ppo", "--steps", "256", "--out", str(out), *TINY]) == 2
    assert "holds a run already" in capsys.readouterr().err
    assert (out / "policy.safetensors").read_bytes() == before
    for bad, fragment in ((["--set", "low.gamma=2"], "low.gamma must lie in [0, 1]"),
                          (["--set", "nonsense=1"], "unknown setting 'nonsense'"),
                          (["--set", "low.learning_rate=fast"], "expected a number"),
                          (["--set", "world.max_speed_mps=-1"], "max_speed_mps"),
                          (["--seed", "-1"], "seed must be >= 0"),
                          (["--set", "low.hidden=[a]"], "hidden must be a list of positive widths"),
                          (["--set", "total_steps=.inf"], "expected a finite number"),
                          (["--set", "env_id=CartPole-v1", "--algo", "ppo"], "continuous (Box) action space")):
        assert main(["train", "--steps", "256", "--out", str(tmp_path / "x"), *bad]) == 2
        err = capsys.readouterr().err
        assert fragment in err and err.count("\n") == 1, err


def test_evaluate_refuses_missing_corrupt_and_foreign_files(tmp_path, capsys):
    assert main(["evaluate", str(tmp_path / "nothing")]) == 2
    assert "no such run folder" in capsys.readouterr().err
    out = tmp_path / "run"
    assert main(["train", "--algo", "ppo", "--steps", "256", "--out", str(out), *TINY]) == 0
    capsys.readouterr()
    st = out / "policy.safetensors"
    st.write_bytes(st.read_bytes()[:-10])
    assert main(["evaluate", str(out)]) == 2
    assert "does not match" in capsys.readouterr().err
    (tmp_path / "junk.json").write_text("[1, 2]")
    (tmp_path / "junk.safetensors").write_bytes(b"xx")
    assert main(["evaluate", str(tmp_path / "junk.json")]) == 2
    assert "not an hppo-uav checkpoint" in capsys.readouterr().err


def test_resume_of_a_finished_run_changes_nothing(tmp_path, capsys):
    a = tmp_path / "a"
    assert main(["train", "--algo", "ppo", "--steps", "512", "--seed", "2", "--out", str(a), *TINY]) == 0
    before = (a / "policy.safetensors").read_bytes()
    assert main(["train", "--resume", str(a), "--quiet"]) == 0
    assert (a / "policy.safetensors").read_bytes() == before
    assert main(["train", "--resume", str(tmp_path / "none")]) == 2
    assert "no config.json" in capsys.readouterr().err
    assert main(["train", "--resume", str(a), "--set", "seed=5"]) == 2
    assert "takes every setting from DIR/config.json" in capsys.readouterr().err


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_saves_a_checkpoint_and_resume_finishes(tmp_path, sig):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "hppo_uav", "train", "--algo", "ppo", "--steps", "200000", "--out", str(out), *TINY]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.time() + 120
    while not (out / "checkpoint.json").exists() and time.time() < deadline:
        time.sleep(0.2)
    assert (out / "checkpoint.json").exists(), proc.stderr.read() if proc.poll() is not None else "no checkpoint"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "resume" in err and "Traceback" not in err
    meta = json.loads((out / "checkpoint.json").read_text())
    assert 0 < meta["global_step"] < 200000
    rows = (out / "metrics.csv").read_text().splitlines()
    assert len(rows) - 1 == meta["iteration"]


def test_suspect_settings_are_one_line_warnings_that_say_why(tmp_path, capsys):
    from hppo_uav.learners.run_config import train_config
    from hppo_uav.learners.train import SuspectSettingWarning, Trainer

    fine = train_config("hppo", "paper-5", 0, 4096, [])
    assert fine.suspect_settings() == []  # the defaults warn of nothing
    odd = train_config("hppo", "paper-5", 0, 64, ["num_envs=3", "num_steps=10", "low_pretrain_steps=64"])
    whys = odd.suspect_settings()
    assert len(whys) == 3 and all("\n" not in w for w in whys)
    assert "the last minibatch holds 6 of 8 samples" in whys[0]  # 30 samples in 4 minibatches: 8, 8, 8, 6
    assert "shorter than subgoals.interval = 20" in whys[1]
    assert "high level is never trained" in whys[2]
    # flat PPO has no sub-goals: only the minibatch warning applies
    assert len(train_config("ppo", "paper-5", 0, 64, ["num_envs=3", "num_steps=10"]).suspect_settings()) == 1
    with pytest.warns(SuspectSettingWarning, match="last minibatch"):
        Trainer(odd, tmp_path / "lib")
    assert main(["train", "--algo", "hppo", "--steps", "64", "--out", str(tmp_path / "cli"), "--quiet",
                 "--set", "num_envs=3", "--set", "num_steps=10", "--set", "low_pretrain_steps=64"]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("hppo-uav: warning: ")]
    assert [line.removeprefix("hppo-uav: warning: ") for line in err] == whys
