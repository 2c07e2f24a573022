"""The Gymnasium face of the simulator: checker, spaces, autoreset modes, episode endings, info."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import hppo_uav
from hppo_uav import ENV_ID, ManeuverEnv, ManeuverVectorEnv, Threat
from hppo_uav.world.physics import EVENT_NAMES, TERM_NAMES
from hppo_uav.world.scenario import FixedMap, save_scenario

CFG = hppo_uav.WorldConfig()
REWARD = CFG.reward


def open_map(start=(100.0, 300.0), target=(900.0, 300.0), heading_deg=0.0, speed=10.0, static=(),
             moving=()) -> FixedMap:
    return FixedMap(start_xy_m=tuple(map(float, start)), target_xy_m=tuple(map(float, target)),
                    heading_deg=heading_deg, speed_mps=speed,
                    static_threats=tuple(Threat(*map(float, t)) for t in static),
                    moving_threats=tuple(Threat(*map(float, t)) for t in moving), name="api-map")


def run_until_end(env: ManeuverEnv, action=(0.0, 0.0), limit=1000):
    """Step a single env with a constant action until the episode ends; return all step outputs."""
    rows = []
    for _ in range(limit):
        row = env.step(np.asarray(action, dtype=np.float64))
        rows.append(row)
        if row[2] or row[3]:
            return rows
    raise AssertionError("episode did not end")


# ---------------------------------------------------------------------------------------------
# Gymnasium's checker and registration.


def _check_quietly(env):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    return [str(w.message) for w in caught]


def test_check_env_paper_preset():
    env = gym.make(ENV_ID, scenario="paper-5")
    assert env.spec is not None and env.spec.id == ENV_ID
    msgs = _check_quietly(env.unwrapped)
    assert msgs == [], msgs
    assert env.observation_space.shape == (14,)


def test_check_env_yaml_scenario(tmp_path):
    m = open_map(start=(30, 150), target=(950, 550), heading_deg=30,
                 static=[(400, 180, 140), (800, 300, 60)], moving=[(470, 380, 40, 0, -2)])
    path = tmp_path / "map.yaml"
    save_scenario(m, path)
    env = gym.make(ENV_ID, scenario=str(path))
    assert env.unwrapped.scenario == m
    msgs = _check_quietly(env.unwrapped)
    assert msgs == [], msgs


def test_check_env_rich_observation():
    env = gym.make(ENV_ID, scenario="paper-10", variant="rich")
    cfg = env.unwrapped.config
    assert cfg.observation == "rich" and cfg.n_rays == 16
    # own 6 (sin/cos heading), threat rays, border rays, velocities, closing speeds, target 4, distance
    assert env.observation_space.shape == (6 + 16 + 16 + 2 * 16 + 16 + 4 + 1,)
    assert _check_quietly(env.unwrapped) == []
    # observation="rich" alone changes the observation, not the number of rays
    assert gym.make(ENV_ID, scenario="paper-10", observation="rich").unwrapped.config.n_rays == 6


def test_make_vec_env_spaces():
    env = hppo_uav.make_vec_env(8, scenario="paper-10", seed=0)
    assert isinstance(env, gym.vector.VectorEnv) and env.num_envs == 8
    assert env.single_observation_space.shape == (14,) and env.single_observation_space.dtype == np.float32
    assert env.observation_space.shape == (8, 14) and env.observation_space.dtype == np.float32
    assert env.single_action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert env.action_space.shape == (8, 2)
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    obs, info = env.reset()
    assert info == {}
    assert obs.shape == (8, 14) and obs.dtype == np.float32 and env.observation_space.contains(obs)
    assert np.all(env.threat_radius > 0) and env.threat_radius.shape == (8, 10)
    # seed=0 seeds the first reset: the same as reset(seed=0) of a fresh env
    obs2, _ = hppo_uav.make_vec_env(8, scenario="paper-10").reset(seed=0)
    np.testing.assert_array_equal(obs, obs2)
    _, rew, term, trunc, _ = env.step(env.action_space.sample())
    assert rew.shape == term.shape == trunc.shape == (8,)
    assert term.dtype == trunc.dtype == np.bool_


def test_make_vec_with_vector_entry_point():
    env = gym.make_vec(ENV_ID, num_envs=4, vectorization_mode="vector_entry_point", scenario="paper-15")
    assert isinstance(env.unwrapped, ManeuverVectorEnv)
    assert env.num_envs == 4 and env.observation_space.shape == (4, 14)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (4, 14)
    assert np.count_nonzero(env.unwrapped.threat_radius[0]) == 15
    for _ in range(5):
        obs, *_ = env.step(np.zeros((4, 2), dtype=np.float32))
    assert env.observation_space.contains(obs)
    env.close()


# ---------------------------------------------------------------------------------------------
# Autoreset.


def _assert_first_obs_of_generated_episode(row):
    """t = 0, the start in the paper's start box, the target in its target box."""
    x, y, t = row[0] * 1000, row[1] * 600, row[4]
    assert t == 0.0
    assert 0 <= x <= 60 + 1e-4 and 0 <= y <= 300 + 1e-4
    assert 0.9 - 1e-7 <= row[-3] <= 1.0 and 500 / 600 - 1e-7 <= row[-2] <= 1.0


def test_next_step_autoreset():
    env = hppo_uav.make_vec_env(8, scenario="paper-10", seed=0, max_steps=5)
    obs, _ = env.reset()
    rng = np.random.default_rng(0)
    ended_at = np.full(8, -1)
    prev_done = np.zeros(8, dtype=bool)
    for k in range(12):
        obs, rew, term, trunc, info = env.step(rng.uniform(-1, 1, (8, 2)))
        for i in np.flatnonzero(prev_done):
            # The step after an ending: the new episode's first observation, nothing else.
            assert rew[i] == 0.0 and not term[i] and not trunc[i]
            assert info["event"][i] == 0 and info["cost"][i] == 0.0
            assert all(info["reward_terms"][name][i] == 0.0 for name in TERM_NAMES)
            _assert_first_obs_of_generated_episode(obs[i])
            assert env.steps[i] == 0
        done = term | trunc
        assert not np.any(term & trunc)
        ended_at[done & (ended_at < 0)] = k
        prev_done = done
    assert np.all(ended_at >= 0)  # every sub-env ended (max_steps=5) and was reset
    # The autoreset layout is the sub-env's next draw: what ManeuverEnv(seed + i) shows after one
    # episode and one reset.
    env2 = hppo_uav.make_vec_env(8, scenario="paper-10", seed=0, max_steps=5)
    env2.reset()
    for _ in range(5):
        _, _, _, trunc, _ = env2.step(np.zeros((8, 2)))
    assert trunc.all()
    obs2, *_ = env2.step(np.zeros((8, 2)))
    for i in (0, 5):
        single = ManeuverEnv("paper-10", max_steps=5)
        single.reset(seed=i)
        run_until_end(single)
        first, _ = single.reset()
        np.testing.assert_array_equal(obs2[i], first)


def test_same_step_autoreset_gives_final_obs():
    kwargs = dict(scenario="paper-10", seed=3, max_steps=5)
    same = hppo_uav.make_vec_env(8, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    nxt = hppo_uav.make_vec_env(8, **kwargs)
    assert same.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    same.reset()
    nxt.reset()
    n_ended = 0
    # Up to the first ending the two modes see the same episodes.
    for a in np.random.default_rng(1).uniform(-1, 1, (5, 8, 2)):
        o_s, r_s, te_s, tr_s, info_s = same.step(a)
        o_n, r_n, te_n, tr_n, info_n = nxt.step(a)
        np.testing.assert_array_equal(r_s, r_n)
        np.testing.assert_array_equal(te_s, te_n)
        np.testing.assert_array_equal(tr_s, tr_n)
        done = te_s | tr_s
        if not done.any():
            assert "final_obs" not in info_s
            np.testing.assert_array_equal(o_s, o_n)
            continue
        n_ended += int(done.sum())
        assert "final_obs" in info_s and "final_info" in info_s
        np.testing.assert_array_equal(info_s["_final_obs"], done)
        np.testing.assert_array_equal(info_s["final_info"]["event"], info_n["event"])
        for i in range(8):
            if done[i]:
                # final_obs is the episode's last observation (what NEXT_STEP returns now);
                # obs is already the next episode's first.
                np.testing.assert_array_equal(info_s["final_obs"][i], o_n[i])
                _assert_first_obs_of_generated_episode(o_s[i])
            else:
                assert info_s["final_obs"][i] is None
                np.testing.assert_array_equal(o_s[i], o_n[i])
        # The SAME_STEP env is one step ahead for those: its next step is step 1 of the new
        # episode, where the NEXT_STEP env only resets.
        o_s, r_s, *_ = same.step(np.zeros((8, 2)))
        o_n, r_n, *_ = nxt.step(np.zeros((8, 2)))
        assert np.allclose(o_s[done, 4], 1 / 5) and np.all(o_n[done, 4] == 0.0) and np.all(r_n[done] == 0)
        break
    assert n_ended > 0


def test_disabled_autoreset_requires_reset():
    env = ManeuverVectorEnv(2, open_map(), max_steps=2, autoreset_mode=AutoresetMode.DISABLED)
    env.reset(seed=0)
    env.step(np.zeros((2, 2)))
    _, _, _, trunc, _ = env.step(np.zeros((2, 2)))
    assert trunc.all()
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros((2, 2)))
    env.reset(options={"reset_mask": np.array([True, True])})
    env.step(np.zeros((2, 2)))


def test_seed_lists_and_partial_resets():
    a, _ = ManeuverVectorEnv(3, "paper-5").reset(seed=[5, 6, 7])
    b, _ = ManeuverVectorEnv(3, "paper-5").reset(seed=5)  # sub-env i gets seed + i
    np.testing.assert_array_equal(a, b)
    c, _ = ManeuverVectorEnv(1, "paper-5").reset(seed=6)
    np.testing.assert_array_equal(a[1], c[0])
    env = ManeuverVectorEnv(3, "paper-5", seed=0)
    env.reset()
    for _ in range(3):
        obs, *_ = env.step(np.zeros((3, 2)))
    obs2, _ = env.reset(options={"reset_mask": np.array([False, True, False])})
    assert np.all(obs2[[0, 2], 4] == obs[[0, 2], 4]) and obs2[1, 4] == 0.0
    np.testing.assert_array_equal(obs2[[0, 2]], obs[[0, 2]])
    assert list(env.steps) == [3, 0, 3]


def test_step_before_reset_is_refused():
    with pytest.raises(gym.error.ResetNeeded):
        ManeuverVectorEnv(1, "paper-5").step(np.zeros((1, 2)))


# ---------------------------------------------------------------------------------------------
# How episodes end, and what each ending pays.


def test_timeout_truncates_only():
    env = ManeuverEnv(open_map(speed=5.0), max_steps=5)
    env.reset(seed=0)
    rows = run_until_end(env)
    assert len(rows) == 5
    for k, (_, _, term, trunc, info) in enumerate(rows[:-1], start=1):
        assert not term and not trunc and info["event"] == "none"
        assert info["reward_terms"]["outcome"] == pytest.approx(-REWARD.time_penalty_per_s * k * CFG.dt_s)
    _, _, term, trunc, info = rows[-1]
    assert trunc and not term
    assert info["event"] == "timeout" and not info["is_success"]
    assert info["reward_terms"]["outcome"] == REWARD.no_arrival_penalty == -5.0
    assert info["reward_terms"]["threats"] == 0.0


def test_arrival_terminates_with_bonus():
    # 10 m/s along +x from x=100 toward a target at x=135 (arrival radius 20): the second step
    # (110 -> 120) crosses the 20 m circle at x = 115.
    env = ManeuverEnv(open_map(target=(135.0, 300.0)))
    env.reset(seed=0)
    rows = run_until_end(env)
    assert len(rows) == 2
    assert rows[0][4]["event"] == "none"
    _, _, term, trunc, info = rows[-1]
    assert term and not trunc
    assert info["event"] == "arrival" and info["is_success"]
    assert info["reward_terms"]["outcome"] == REWARD.arrival_bonus == 60.0
    np.testing.assert_allclose(env.batch.pos[0], [115.0, 300.0], atol=1e-9)
    assert env.flight().event == "arrival"


def test_collision_terminates_with_penalty_and_cost():
    # 15 m/s along +x from x=100; threat centre x=150, R=22: the second step (115 -> 130) enters
    # the disc at x = 128.
    env = ManeuverEnv(open_map(speed=15.0, static=[(150.0, 300.0, 22.0)]))
    env.reset(seed=0)
    rows = run_until_end(env)
    assert len(rows) == 2
    _, _, term, trunc, info = rows[-1]
    assert term and not trunc
    assert info["event"] == "collision" and not info["is_success"]
    assert info["reward_terms"]["threats"] == REWARD.collision_penalty == -50.0
    assert info["reward_terms"]["outcome"] == REWARD.no_arrival_penalty
    assert info["cost"] == 1.0
    assert abs(info["clearance_m"]) <= 1e-9  # the UAV stops at the point of contact
    np.testing.assert_allclose(env.batch.pos[0], [128.0, 300.0], atol=1e-9)
    # The first step kept 35 - 22 = 13 m > d_safe: no cost.
    assert rows[0][4]["cost"] == 0.0 and rows[0][4]["clearance_m"] == pytest.approx(13.0)


def test_moving_threat_collision_terminates():
    # A threat coming head-on at 20 m/s: static at its start it would never be reached in 2 steps.
    env = ManeuverEnv(open_map(speed=10.0, moving=[(175.0, 300.0, 10.0, -20.0, 0.0)]))
    env.reset(seed=0)
    rows = run_until_end(env)
    # closing speed 30 m/s, gap 75 - 10 = 65 m: contact during step 3
    assert len(rows) == 3 and rows[-1][4]["event"] == "collision"
    still = ManeuverEnv(open_map(speed=10.0, static=[(175.0, 300.0, 10.0)]))
    still.reset(seed=0)
    for _ in range(3):
        assert still.step(np.zeros(2))[4]["event"] == "none"


def test_safety_margin_costs_without_ending():
    # Passing 5 m from the edge of a threat: inside d_safe = 10 m, outside R.
    env = ManeuverEnv(open_map(speed=10.0, static=[(150.0, 320.0, 15.0)]))
    env.reset(seed=0)
    costs = []
    for _ in range(10):
        _, _, term, trunc, info = env.step(np.zeros(2))
        assert not term and not trunc
        costs.append(info["cost"])
        assert info["clearance_m"] >= 5.0 - 1e-9
    assert max(costs) == 1.0 and costs[0] == 0.0


@pytest.mark.parametrize(("start", "heading"), [((5.0, 300.0), 180.0), ((995.0, 300.0), 0.0),
                                                ((500.0, 5.0), -90.0), ((500.0, 595.0), 90.0)])
def test_leaving_the_arena(start, heading):
    env = ManeuverEnv(open_map(start=start, heading_deg=heading, target=(500.0, 300.0)))
    env.reset(seed=0)
    _, _, term, trunc, info = env.step(np.zeros(2))
    assert term and not trunc
    assert info["event"] == "out_of_bounds"
    assert info["reward_terms"]["threats"] == REWARD.out_of_bounds_penalty
    assert info["cost"] == 1.0
    x, y = env.batch.pos[0]
    assert not (0 <= x <= 1000 and 0 <= y <= 600)


def test_avoidance_bonus_paid_once_per_threat():
    """Fly past a threat, turn, fly past it again: two engage/leave cycles, one bonus."""
    engage = 30.0
    threat = np.array([200.0, 280.0])
    env = ManeuverEnv(open_map(speed=10.0, static=[(200.0, 280.0, 5.0)]),
                      reward={"avoid_engage_range_m": engage})
    env.reset(seed=0)
    bonuses, edges = [], []
    for t in range(60):
        a = (0.0, -1.0) if 13 <= t < 20 else (0.0, 0.0)
        _, _, term, trunc, info = env.step(np.array(a))
        bonuses.append(info["reward_terms"]["threats"])
        edges.append(float(np.hypot(*(env.batch.pos[0] - threat)) - 5.0))
        if term or trunc:
            break
    inside = np.array(edges) < engage
    cycles = int(np.sum(inside[:-1] & ~inside[1:]))  # engaged, then left the engage range
    assert cycles >= 2
    paid = [b for b in bonuses if b > 0]
    assert paid == [REWARD.avoid_bonus]
    first_leave = int(np.argmax(inside[:-1] & ~inside[1:])) + 1
    assert bonuses[first_leave] == REWARD.avoid_bonus
    assert env.batch.threats_avoided[0] == 1


def test_avoidance_bonus_bounded_in_random_episodes():
    """Over random episodes of paper-15 the bonus never exceeds one per threat per episode."""
    env = ManeuverVectorEnv(16, "paper-15", seed=11, max_steps=200)
    env.reset()
    rng = np.random.default_rng(2)
    k = 15
    total = np.zeros(16)
    prev_done = np.zeros(16, dtype=bool)
    paid_any = 0
    for _ in range(600):
        _, _, term, trunc, info = env.step(rng.uniform(-1, 1, (16, 2)) * [0.3, 1.0])
        total[prev_done] = 0.0
        r_p = info["reward_terms"]["threats"]
        bonus = np.where(r_p > 0, r_p, 0.0)
        total += bonus
        paid_any += int((bonus > 0).sum())
        assert np.all(total <= k * REWARD.avoid_bonus + 1e-6)
        assert np.all(np.mod(bonus, REWARD.avoid_bonus) == 0)
        assert np.all(env.threats_avoided <= k)
        prev_done = term | trunc
    assert paid_any > 0


def test_info_has_all_reward_terms_every_step():
    env = ManeuverVectorEnv(4, "paper-5", seed=0, max_steps=10)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(25):
        _, _, _, _, info = env.step(rng.uniform(-1, 1, (4, 2)))
        terms = {k: v for k, v in info["reward_terms"].items() if not k.startswith("_")}
        assert set(terms) == set(TERM_NAMES) == {"approach", "safety", "motion", "threats", "outcome"}
        for name, v in terms.items():
            assert v.shape == (4,) and np.all(np.isfinite(v))
            # Gymnasium's vector masks: False only for sub-envs that were merely reset this step
            np.testing.assert_array_equal(info["reward_terms"][f"_{name}"], info["_event"])
        for key in ("event", "cost", "clearance_m", "is_success"):
            assert info[key].shape == (4,)
    single = ManeuverEnv("paper-5", max_steps=10)
    single.reset(seed=0)
    for _ in range(10):
        *_, info = single.step(single.action_space.sample())
        assert set(info["reward_terms"]) == set(TERM_NAMES)
        assert all(isinstance(v, float) and math.isfinite(v) for v in info["reward_terms"].values())
        assert info["event"] in EVENT_NAMES


def test_observation_layout_of_a_fixed_map():
    """The 14 numbers of section 4.1 for a known state."""
    m = open_map(start=(100.0, 300.0), target=(900.0, 500.0), heading_deg=90.0, speed=12.0,
                 static=[(100.0, 400.0, 50.0)])
    env = ManeuverEnv(m)
    obs, _ = env.reset(seed=0)
    assert obs[0] == pytest.approx(0.1) and obs[1] == pytest.approx(0.5)
    assert obs[2] == pytest.approx(12 / 15) and obs[3] == pytest.approx(0.5) and obs[4] == 0.0
    # ray 0 looks along the heading (+y) and meets the threat edge 50 m ahead; ray 3 looks back
    assert obs[5] == pytest.approx(50 / 200) and obs[8] == pytest.approx(1.0)
    assert obs[11] == pytest.approx(0.9) and obs[12] == pytest.approx(500 / 600)
    phi = math.atan2(200.0, 800.0) - math.pi / 2
    assert obs[13] == pytest.approx(phi / math.pi, abs=1e-6)


def test_rich_observation_layout():
    """Rich: the rays' hit-threat velocities in the body frame (/Vmax) and the target distance."""
    m = open_map(start=(100.0, 300.0), target=(900.0, 500.0), heading_deg=90.0, speed=12.0,
                 moving=[(100.0, 400.0, 50.0, 3.0, 1.5)])
    env = ManeuverEnv(m, observation="rich")
    n = env.config.n_rays
    obs, _ = env.reset(seed=0)
    assert obs.shape == (5 + 3 * n + 4,)
    assert obs[5] == pytest.approx(50 / 200)
    vel = obs[5 + n:5 + 3 * n].reshape(n, 2)
    # facing +y: forward = vy, left = -vx
    assert vel[0] == pytest.approx([1.5 / 15, -3.0 / 15])
    seen = obs[5:5 + n] < 1.0
    assert np.all(vel[~seen] == 0.0)
    assert obs[-1] == pytest.approx(math.hypot(800, 200) / math.hypot(1000, 600))
    assert obs[-4] == pytest.approx(0.9) and obs[-3] == pytest.approx(500 / 600)
