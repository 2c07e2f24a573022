"""The replay page without a browser: what the flight records hold (the world's own info), what the
page embeds, its size, the command's one-line errors, and ``evaluate --replay``."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

from hppo_uav.cli import main
from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.evaluation import TEST_SEED_BASE
from hppo_uav.rollout import fly
from hppo_uav.viz.replay import ReplayFlight, page_data, page_html
from hppo_uav.world.physics import TERM_NAMES


def _embedded(html: str) -> dict:
    m = re.search(r'<script id="replay-data" type="application/json">(.*?)</script>', html, re.S)
    assert m, "the page embeds its data"
    return json.loads(m.group(1))


def test_flight_records_the_worlds_rays_terms_and_actions():
    """Rays, reward terms and actions in the Flight are what the env handed out, step by step."""
    from hppo_uav.controllers.greedy import GreedyAvoidController

    env = ManeuverEnv("paper-10")
    ctl = GreedyAvoidController(env.config)
    obs, _ = env.reset(seed=5)
    rays = env.config.observation_layout()["rays"]
    seen, terms, actions, rewards = [obs[rays].copy()], [], [], []
    while True:
        a = ctl(obs[None])[0]
        obs, r, term, trunc, info = env.step(a)
        seen.append(obs[rays].copy())
        terms.append([info["reward_terms"][n] for n in TERM_NAMES])
        actions.append(a)
        rewards.append(r)
        if term or trunc:
            break
    flight = env.flight()
    np.testing.assert_array_equal(flight.ray_fractions, np.array(seen))
    np.testing.assert_allclose(flight.reward_terms, np.array(terms), rtol=1e-6)
    np.testing.assert_allclose(flight.actions, np.array(actions))
    # The reward is the weighted sum of the terms (paper section 4.3): the page plots w_i * R_i.
    np.testing.assert_allclose((flight.reward_terms * flight.reward_weights).sum(axis=1), rewards, atol=1e-4)
    assert flight.ray_fractions.shape == (flight.steps + 1, env.config.n_rays)


def test_hppo_subgoals_are_recorded_as_the_policy_chose_them():
    from hppo_uav.learners import SHIPPED_POLICIES
    from hppo_uav.learners.policy import TrainedPolicy

    policy = TrainedPolicy.load(SHIPPED_POLICIES / "paper-5")
    env = ManeuverEnv("paper-5", config=policy.world)
    flight = fly(env, policy, seed=TEST_SEED_BASE + 1)
    g, k, m = flight.subgoal_xy_m, flight.subgoal_step, flight.subgoal_interval
    assert g.shape == (flight.steps, 2) and k.shape == (flight.steps,) and m == policy.subgoals.interval
    assert k[0] == 0 and (k < m).all() and (k >= 0).all()
    # Within an interval the sub-goal stays put; a new one starts its count at 0.
    same = k[1:] == k[:-1] + 1
    np.testing.assert_array_equal(g[1:][same], g[:-1][same])
    assert (k[1:][~same] == 0).all()
    # The same flight with the recording is the flight without it (recording changes nothing).
    policy.reset()
    again = fly(env, lambda o: policy(o), seed=TEST_SEED_BASE + 1)
    np.testing.assert_array_equal(again.positions_m, flight.positions_m)
    assert again.subgoal_xy_m is None


def _loiter(turn: float):
    """A controller that circles at minimum speed near the start: a 600-step timeout."""
    return lambda obs: np.tile([-1.0, turn], (len(obs), 1))


def test_a_600_step_page_of_three_controllers_stays_under_2_mb():
    env = ManeuverEnv("paper-15", config={"observation": "rich", "n_rays": 16})
    turns = (1.0, -1.0, 0.3)
    for seed in range(TEST_SEED_BASE, TEST_SEED_BASE + 50):
        flights = [fly(env, _loiter(t), seed=seed) for t in turns]
        if all(f.event == "timeout" for f in flights):
            break
    assert all(f.steps == 600 for f in flights), "loitering flights time out"
    # As large as a page gets: 16 rays, and sub-goals on every flight too.
    entries = [ReplayFlight(f"loiter {t}", dataclasses.replace(
        f, subgoal_xy_m=f.positions_m[1:] + 30.0, subgoal_step=np.arange(600) % 20, subgoal_interval=20))
        for f, t in zip(flights, turns, strict=True)]
    size = len(page_html(entries, "size check").encode())
    assert size <= 2_000_000, f"{size / 1e6:.2f} MB"


def test_page_embeds_each_flight_rounded_and_the_scenario_once(tmp_path):
    env = ManeuverEnv("paper-5")
    from hppo_uav.controllers.greedy import GreedyAvoidController

    a = fly(env, GreedyAvoidController(env.config), seed=TEST_SEED_BASE)
    b = fly(env, _loiter(1.0), seed=TEST_SEED_BASE)
    html = page_html([ReplayFlight("reactive", a), ReplayFlight("loiter", b)], "t <b>&", "s")
    data = _embedded(html)
    assert "<title>t &lt;b&gt;&amp;</title>" in html
    assert "http" not in html.split("<script")[0] + "".join(re.findall(r'src="[^"]*"', html)), "nothing fetched"
    assert data["max_steps"] == max(a.steps, b.steps)
    f0 = data["flights"][0]
    np.testing.assert_allclose(np.c_[f0["x"], f0["y"]], a.positions_m, atol=0.006)
    np.testing.assert_allclose(np.array(f0["terms"]).T, a.reward_terms * a.reward_weights, atol=6e-5)
    np.testing.assert_allclose(f0["return"][-1], a.rewards.sum(), atol=1e-2)
    assert f0["event"] == a.event and f0["rays"]["fractions"][0] == pytest.approx(a.ray_fractions[0], abs=6e-4)
    tracks = data["threats"]["tracks"]
    assert len(tracks) == int(b.threat_moving.sum()) and len(tracks[0]) == 2 * (data["max_steps"] + 1)
    other = fly(env, _loiter(1.0), seed=TEST_SEED_BASE + 1)
    with pytest.raises(ValueError, match="same scenario"):
        page_data([ReplayFlight("a", a), ReplayFlight("b", other)], "x")


@pytest.mark.parametrize(("argv", "fragment"), [
    (["nonsense"], "nonsense: not a run folder or policy file"),
    (["reactive", "--compare", "planner,,"], "empty name"),
    (["reactive", "--compare", "reactive"], "named twice"),
    (["reactive", "--seed", "-1"], "--seed must be >= 0"),
    (["reactive", "--scenario", "nowhere-7"], "unknown scenario"),
    (["shipped", "--scenario", "scenarios/crossing.yaml"], "no shipped policy"),
])
def test_bad_input_is_one_line_exit_2_nothing_written(argv, fragment, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(Path(__file__).resolve().parent.parent)
    out = tmp_path / "page.html"
    assert main(["replay", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("hppo-uav: error:") and fragment in err and "\n" not in err, err
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_out_must_be_html(tmp_path, capsys):
    assert main(["replay", "reactive", "--out", str(tmp_path / "x.png")]) == 2
    assert "must end in .html" in capsys.readouterr().err and list(tmp_path.iterdir()) == []


def test_evaluate_replay_writes_the_first_failure_of_each_kind(tmp_path, capsys):
    folder = tmp_path / "pages"
    assert main(["evaluate", "--algo", "reactive", "--scenario", "paper-15", "--episodes", "12", "--json",
                 "--replay", str(folder)]) == 0
    events = json.loads(capsys.readouterr().out)["per_episode"]["event"]
    want = {f"{kind}-seed{events.index(kind)}.html" for kind in ("collision", "out_of_bounds", "timeout")
            if kind in events}
    assert want, "12 reactive flights on paper-15 include a failure"
    assert {p.name for p in folder.iterdir()} == want
    for name in want:
        data = _embedded((folder / name).read_text())
        assert data["flights"][0]["event"] == name.split("-seed")[0]


def test_the_general_policy_flies_a_map_that_shipped_has_no_policy_for(monkeypatch):
    """`general` names the shipped general policy; it flies a fixed map of no preset, in its own
    (16-ray) world, where `shipped` has no H-PPO policy to offer."""
    from hppo_uav.errors import UserError
    from hppo_uav.replays import fly_replay, resolve

    monkeypatch.chdir(Path(__file__).resolve().parent.parent)
    flyer = resolve("general", "scenarios/crossing.yaml")
    assert flyer.label.startswith("SAC (shipped general)")
    flight = fly_replay(flyer, "scenarios/crossing.yaml", 0).flight
    assert flight.ray_fractions.shape[1] == 16
    with pytest.raises(UserError, match="no shipped policy for scenario 'crossing'"):
        resolve("shipped", "scenarios/crossing.yaml")
