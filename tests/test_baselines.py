"""The baselines of the comparison: the planner with full knowledge, the reactive controller, the
SB3 learners behind our run-folder interface, and the optimality gap."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hppo_uav.cli import main
from hppo_uav.controllers.greedy import GreedyAvoidController
from hppo_uav.controllers.planner import Planner, PlannerConfig, PlannerController
from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.evaluation import TEST_SEED_BASE, optimality_gap
from hppo_uav.rollout import fly
from hppo_uav.world.scenario import FixedMap, Threat

EMPTY = FixedMap(start_xy_m=(50.0, 100.0), target_xy_m=(900.0, 500.0), heading_deg=25.0, name="empty")
BLOCKED = FixedMap(start_xy_m=(50.0, 300.0), target_xy_m=(950.0, 300.0), heading_deg=0.0,
                   static_threats=(Threat(500.0, 300.0, 150.0),), name="one-threat-ahead")
CROSSING = FixedMap(start_xy_m=(50.0, 300.0), target_xy_m=(950.0, 300.0), heading_deg=0.0,
                    static_threats=(Threat(300.0, 420.0, 90.0), Threat(700.0, 170.0, 110.0)),
                    moving_threats=(Threat(500.0, 560.0, 80.0, vx_mps=0.0, vy_mps=-4.0),), name="crossing")


def _fly_plan(env: ManeuverEnv, seed: int | None = None):
    """Plan from the reset state, then fly the plan's actions through the env's own step."""
    env.reset(seed=seed)
    plan = Planner(env.config, (env.scenario.arena.length_m, env.scenario.arena.width_m)).plan_env(env)
    clearances, info = [], {"event": "none"}
    for action in plan.actions:
        _, _, terminated, truncated, info = env.step(action)
        clearances.append(info["clearance_m"])
        if terminated or truncated:
            break
    return plan, env.flight(), info, clearances


@pytest.mark.parametrize("scenario, seed", [(EMPTY, None), (BLOCKED, None), (CROSSING, None),
                                            ("paper-5", TEST_SEED_BASE), ("paper-10", TEST_SEED_BASE + 3),
                                            ("paper-15", TEST_SEED_BASE + 4)])
def test_every_plan_flies_through_the_simulator_and_arrives(scenario, seed):
    env = ManeuverEnv(scenario)
    plan, flight, info, clearances = _fly_plan(env, seed)
    assert plan.found, "these scenarios are solvable"
    assert info["event"] == "arrival" and flight.event == "arrival"
    assert len(plan.actions) == flight.steps, "the plan ends on the arrival step"
    assert min(clearances) > 0.0, "never inside a threat"
    assert np.all(np.abs(plan.actions) <= 1.0)
    assert flight.path_length_m == pytest.approx(plan.length_m, rel=1e-9)
    # No path is shorter than the straight line to the arrival circle.
    straight = math.dist(flight.positions_m[0], flight.target_xy_m) - env.config.arrival_radius_m
    assert plan.length_m >= straight - 1e-6


def test_planner_goes_around_a_threat_and_is_near_the_straight_line_when_free():
    free = ManeuverEnv(EMPTY)
    plan, _, _, _ = _fly_plan(free)
    straight = math.dist(EMPTY.start_xy_m, EMPTY.target_xy_m) - free.config.arrival_radius_m
    assert plan.length_m <= 1.05 * straight
    blocked = ManeuverEnv(BLOCKED)
    plan_b, flight_b, _, _ = _fly_plan(blocked)
    assert plan_b.length_m > 1.02 * (900.0 - 20.0), "the threat on the line forces a detour"
    assert np.abs(flight_b.positions_m[:, 1] - 300.0).max() > 150.0, "it flies around the circle"


def test_planner_proves_an_enclosed_target_unsolvable():
    ring = tuple(Threat(800.0 + 120.0 * math.cos(a), 300.0 + 120.0 * math.sin(a), 45.0)
                 for a in np.linspace(0, 2 * math.pi, 16, endpoint=False))
    env = ManeuverEnv(FixedMap(start_xy_m=(50.0, 300.0), target_xy_m=(800.0, 300.0), static_threats=ring))
    env.reset()
    settings = PlannerConfig(searches=((1.5, 3000, False, 10.0),))
    plan = Planner(env.config, (1000.0, 600.0), settings).plan_env(env)
    assert plan.status == "unsolvable" and plan.reason == "disconnected"
    assert not plan.found and len(plan.actions) == 0 and math.isnan(plan.length_m)


def test_planner_controller_replays_its_plan_in_fly():
    env = ManeuverEnv("paper-5")
    ctl = PlannerController(env)
    flights = [fly(env, ctl, seed=TEST_SEED_BASE + j) for j in (3, 5)]
    assert len(ctl.plans) == 2
    for flight, plan in zip(flights, ctl.plans, strict=True):
        assert plan.status in ("solved", "unsolvable", "not found")
        if plan.found:
            assert flight.event == "arrival"


@pytest.mark.parametrize("scenario", [EMPTY, BLOCKED])
def test_reactive_controller_arrives_with_the_agents_sensors_only(scenario):
    env = ManeuverEnv(scenario)
    flight = fly(env, GreedyAvoidController(env.config))
    assert flight.event == "arrival"
    if scenario is BLOCKED:
        assert np.abs(flight.positions_m[:, 1] - 300.0).max() > 150.0


def test_optimality_gap_on_the_episodes_both_solved():
    mine = {"event": ["arrival", "arrival", "collision", "arrival"], "length_m": [1100.0, 1300.0, 400.0, 900.0]}
    ref = {"event": ["arrival", "arrival", "arrival", "timeout"], "length_m": [1000.0, 1000.0, 1000.0, 800.0]}
    gap = optimality_gap(mine, ref)
    assert gap["episodes_both_arrived"] == 2
    assert gap["excess_length_pct"] == pytest.approx(20.0)  # +10 % and +30 %
    lo, hi = gap["excess_length_pct_ci95"]
    assert lo < 20.0 < hi
    assert gap["median_length_ratio"] == pytest.approx(1.2)
    assert optimality_gap({"event": ["collision"], "length_m": [1.0]}, ref)["episodes_both_arrived"] == 0


@pytest.mark.parametrize("algo", ["sac", "ddpg", "sb3-ppo"])
def test_exported_sb3_actor_acts_as_sb3_predicts(algo, tmp_path):
    from hppo_uav.learners.baselines import SB3Config, export_policy, make_env, make_model
    from hppo_uav.learners.policy import TrainedPolicy

    cfg = SB3Config.from_dict({"algo": algo, "total_steps": 400, "num_envs": 4, "learning_starts": 100,
                               "n_steps": 32, "batch_size": 64, "buffer_size": 2000})
    env, venv = make_env(cfg)
    model = make_model(cfg, env)
    model.learn(400)
    export_policy(tmp_path / "policy", cfg, model, env, venv, model.num_timesteps)
    policy = TrainedPolicy.load(tmp_path)
    raw = env.get_original_obs()
    expected, _ = model.predict(env.normalize_obs(raw), deterministic=True)
    np.testing.assert_allclose(policy(raw), expected, atol=1e-5)
    assert policy.algo == algo


def test_train_sac_then_evaluate_with_gap_against_the_planner(tmp_path, capsys):
    run = tmp_path / "sac"
    assert main(["train", "--algo", "sac", "--steps", "300", "--out", str(run), "--quiet",
                 "--set", "learning_starts=100", "--set", "num_envs=4", "--set", "log_every_steps=100"]) == 0
    for name in ("config.json", "metrics.csv", "policy.json", "policy.safetensors"):
        assert (run / name).is_file()
    capsys.readouterr()
    three = ["--seed", "3", "--episodes", "3", "--json"]  # test seeds 3-5: quick plans
    assert main(["evaluate", "--algo", "planner", "--scenario", "paper-5", *three]) == 0
    planner = json.loads(capsys.readouterr().out)
    assert planner["algo"] == "planner" and planner["planner"]["plans_found"] <= planner["events"]["arrival"]
    ref = tmp_path / "planner.json"
    ref.write_text(json.dumps(planner))
    assert main(["evaluate", "--algo", "reactive", *three, "--reference", str(ref)]) == 0
    reactive = json.loads(capsys.readouterr().out)
    assert reactive["algo"] == "reactive" and "optimality_gap" in reactive
    over = reactive["success_over_planner_solved"]  # beside the success over all scenarios
    solved = [j for j, s in enumerate(planner["planner"]["status"]) if s == "solved"]
    assert over["episodes"] == len(solved) == planner["planner"]["outcomes"]["solved"]
    assert over["success_rate"] == pytest.approx(
        sum(reactive["per_episode"]["event"][j] == "arrival" for j in solved) / max(1, len(solved)))
    assert main(["evaluate", str(run), *three, "--reference", str(ref)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["algo"] == "sac" and len(out["per_episode"]["event"]) == 3
    assert out["optimality_gap"]["episodes_both_arrived"] <= 3


@pytest.mark.parametrize("argv, fragment", [
    (["evaluate"], "give either a policy"),
    (["evaluate", "runs/x", "--algo", "planner"], "give either a policy"),
    (["train", "--algo", "sac", "--resume"], "do not resume"),
    (["train", "--algo", "sac", "--set", "gradient_steps=0"], "gradient_steps must be >= 1"),
    (["train", "--algo", "ddpg", "--set", "n_epoch=3"], "unknown setting 'n_epoch'"),
    (["evaluate", "--algo", "reactive", "--reference", "missing.json"], "--reference missing.json"),
])
def test_baseline_bad_input_is_one_line_exit_2(argv, fragment, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hppo-uav: error:") and fragment in err and len(err.splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_grid_runner_tests_controllers_and_sb3_runs_and_tabulates_the_gap(tmp_path):
    from hppo_uav.experiments import targets

    def job(algo, folder, steps=0, sets=()):
        return {"algo": algo, "scenario": "paper-5", "seed": 0, "budget": "smoke", "steps": steps, "episodes": 1,
                "set": list(sets), "tag": "", "threads": 1, "dir": str(tmp_path / folder)}

    planner = targets.run_one(job("planner", "planner-paper-5"))
    assert planner["planner"]["plans_found"] <= planner["events"]["arrival"]
    assert len(planner["per_episode"]["event"]) == 1
    sac = targets.run_one(job("sac", "sac-paper-5-smoke-s0", 200, ["learning_starts=50", "num_envs=4"]))
    assert sac["steps"] == 200 and (tmp_path / "sac-paper-5-smoke-s0" / "policy.json").is_file()
    meta = json.loads((tmp_path / "sac-paper-5-smoke-s0" / "policy.json").read_text())
    assert sac["commit"] == meta["commit"] and planner["commit"], "each record names the code that made it"
    again = targets.run_one(job("sac", "sac-paper-5-smoke-s0", 200, ["learning_starts=50", "num_envs=4"]))
    assert json.dumps(again) == json.dumps(sac), "a finished run is read back, not redone"
    table = targets.summarize(targets.collect(tmp_path))
    rows = [line for line in table.splitlines() if "| paper-5 |" in line]
    assert [r.split("|")[3].strip() for r in rows] == ["planner", "sac"]
    assert rows[0].split("|")[-2].strip() == "" and rows[0].count("|") == rows[1].count("|")
    assert all(r.split("|")[6].strip().endswith(")*") for r in rows), "one run: its interval is over episodes, marked"
    plain = (tmp_path / "sac-paper-5-smoke-s0" / "eval.json").read_text()
    shielded = targets.run_one({**job("sac", "sac-paper-5-smoke-s0", 200, ["learning_starts=50", "num_envs=4"]),
                                "shield": "hold"})
    assert (tmp_path / "sac-paper-5-smoke-s0" / "eval.json").read_text() == plain, "the run is not tested again"
    assert shielded["tag"] == "+shield-hold" and shielded["commit"] == sac["commit"]
    assert shielded["shield"]["decisions"] == sum(shielded["per_episode"]["time_s"])
    rows = [line for line in targets.summarize(targets.collect(tmp_path)).splitlines() if "| paper-5 |" in line]
    assert [r.split("|")[3].strip() for r in rows] == ["planner", "sac", "sac (+shield-hold)"]


@pytest.mark.parametrize("flag", [["--threads", "-1"], ["--workers", "0"]])
def test_targets_bad_threads_or_workers_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, flag):
    from hppo_uav.experiments import targets

    out = tmp_path / "grid"
    assert targets.main([*flag, "--algos", "ppo", "--scenarios", "paper-5", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {' '.join(flag)}") and "\n" not in err
    assert not out.exists()


def test_targets_summarize_seeds_keeps_only_those_seeds_runs(capsys):
    """--summarize with --seeds tabulates only the named seeds' records (the committed first tuning's grid)."""
    import statistics
    from pathlib import Path

    from hppo_uav.experiments import targets

    records = Path(__file__).resolve().parent.parent / "results" / "paper-first-tuning" / "records"
    assert targets.main(["--summarize", str(records), "--seeds", "0", "1", "2"]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if "| paper-5 | hppo |" in line)
    cells = [c.strip() for c in row.split("|")]
    mean = statistics.mean(json.loads((records / f"hppo-paper-5-paper-s{s}" / "eval.json").read_text())["success_rate"]
                           for s in (0, 1, 2))
    assert cells[4] == "3" and cells[6].startswith(f"{100 * mean:.1f} (")
    assert targets.main(["--summarize", str(records)]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if "| paper-5 | hppo |" in line)
    assert row.split("|")[4].strip() == "5", "without --seeds every seed's run counts"
