"""Property tests of the environments under arbitrary action sequences (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hppo_uav import ManeuverEnv, ManeuverVectorEnv, Threat, WorldConfig
from hppo_uav.world.physics import EVENT_NAMES, TERM_NAMES
from hppo_uav.world.scenario import FixedMap


def wrap_np(a):
    """Reference angle wrap to (-pi, pi] in numpy (independent of the kernel's formula)."""
    out = np.mod(np.asarray(a, dtype=np.float64) + math.pi, 2.0 * math.pi) - math.pi  # [-pi, pi)
    return np.where(out <= -math.pi, out + 2.0 * math.pi, out)


def triangle_wave(x, length):
    """A point moving on [0, length] with mirror reflection at both ends, unfolded position x."""
    m = np.mod(x, 2.0 * length)
    return np.where(m <= length, m, 2.0 * length - m)


PRESET_NAMES = ["paper-5", "paper-10", "paper-15"]
seeds = st.integers(0, 2**31 - 1)
presets = st.sampled_from(PRESET_NAMES)


def action_arrays(n_envs, min_steps=1, max_steps=80, bound=1.0):
    """(T, n_envs, 2) actions with entries in [-bound, bound]."""
    return st.integers(min_steps, max_steps).flatmap(
        lambda t: arrays(np.float64, (t, n_envs, 2),
                         elements=st.floats(-bound, bound, allow_nan=False, allow_infinity=False)))


def _step_all(env, actions):
    """Step through every action; return the per-step outputs as lists."""
    out = []
    for a in actions:
        obs, rew, term, trunc, info = env.step(a)
        out.append((obs, rew, term, trunc, info["event"], np.stack([info["reward_terms"][k] for k in TERM_NAMES])))
    return out


# ---------------------------------------------------------------------------------------------
# Kinematics.


@given(seed=seeds, scenario=presets, actions=action_arrays(4, max_steps=120, bound=4.0))
def test_kinematic_limits_and_update(seed, scenario, actions):
    """Speed within [Vmin, Vmax], heading in (-pi, pi], turn limits, and eq. (4) itself."""
    env = ManeuverVectorEnv(4, scenario, seed=seed, max_steps=40)
    cfg = env.config
    env.reset()
    dt = cfg.dt_s
    lat_max = cfg.max_overload_g * cfg.gravity_mps2
    done_before = np.zeros(4, dtype=bool)
    for a in actions:
        pos0, v0, b0 = env.pos.copy(), env.speed.copy(), env.heading.copy()
        obs, _, term, trunc, info = env.step(a)
        v1, b1 = env.speed, env.heading
        assert np.all((v1 >= cfg.min_speed_mps) & (v1 <= cfg.max_speed_mps))
        assert np.all((b1 > -math.pi) & (b1 <= math.pi))
        assert env.observation_space.contains(obs)
        live = ~done_before  # sub-envs that stepped (the others were reset by NEXT_STEP)
        db = wrap_np(b1 - b0)[live]
        assert np.all(np.abs(db) <= cfg.max_turn_rate_rad_s * dt + 1e-9)
        assert np.all(v0[live] * np.abs(db) / dt <= lat_max + 1e-9)
        # Eq. (4) with the clipped action, as an independent re-implementation.
        ac = np.clip(a, -1.0, 1.0)
        v_want = np.clip(v0 + ac[:, 0] * cfg.max_accel_mps2 * dt, cfg.min_speed_mps, cfg.max_speed_mps)
        w_cap = lat_max / v0
        w_want = np.clip(ac[:, 1] * cfg.max_turn_rate_rad_s, -w_cap, w_cap)
        b_want = wrap_np(b0 + w_want * dt)
        np.testing.assert_allclose(v1[live], v_want[live], rtol=0, atol=1e-9)
        np.testing.assert_allclose(wrap_np(b1 - b_want)[live], 0.0, rtol=0, atol=1e-9)
        moved = live & (info["event"] == 0)  # full steps (an ending step may stop on contact)
        step = v0[:, None] * dt * np.stack([np.cos(b0), np.sin(b0)], axis=1)
        np.testing.assert_allclose(env.pos[moved], (pos0 + step)[moved], rtol=0, atol=1e-9)
        done_before = term | trunc


@given(seed=seeds, actions=action_arrays(3, max_steps=60, bound=6.0))
def test_out_of_range_actions_are_clipped(seed, actions):
    """Actions outside [-1, 1]^2 act exactly like their clipped values."""
    raw = ManeuverVectorEnv(3, "paper-10", seed=seed)
    clipped = ManeuverVectorEnv(3, "paper-10", seed=seed)
    raw.reset()
    clipped.reset()
    a_out = _step_all(raw, actions)
    b_out = _step_all(clipped, np.clip(actions, -1.0, 1.0))
    for x, y in zip(a_out, b_out, strict=True):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)


def _fast_threat_map(threats, start, heading):
    return FixedMap(start_xy_m=start, target_xy_m=(990.0, 590.0), heading_deg=heading, speed_mps=5.0,
                    static_threats=(Threat(900.0, 100.0, 20.0),),
                    moving_threats=tuple(threats), name="fast-threats")


fast_threats = st.lists(
    st.builds(lambda x, y, r, s, a: Threat(x, y, r, s * math.cos(a), s * math.sin(a)),
              st.floats(0, 1000), st.floats(0, 600), st.floats(1, 15), st.floats(20, 300),
              st.floats(-math.pi, math.pi)),
    min_size=1, max_size=6)


@settings(max_examples=30)
@given(threats=fast_threats, seed=st.integers(0, 1000), heading=st.floats(-180, 180))
def test_moving_threats_stay_in_the_arena(threats, seed, heading):
    """Fast threats over long episodes: centres stay inside, and follow the mirror-reflection
    (triangle wave) path x(t) = tri(x0 + vx t) exactly."""
    fm = _fast_threat_map(threats, (500.0, 300.0), heading)
    env = ManeuverVectorEnv(2, fm, max_steps=100_000)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    x0 = np.array([[t.x_m, t.y_m] for t in threats])
    v = np.array([[t.vx_mps, t.vy_mps] for t in threats])
    arena = np.array([1000.0, 600.0])
    sl = slice(1, 1 + len(threats))
    longest = 0
    for _ in range(400):
        # mostly tight circles so the UAV survives long; speed drops to V_min
        env.step(np.column_stack([np.full(2, -1.0), rng.uniform(0.5, 1.0, 2)]))
        tp = env.threat_pos[:, sl]
        assert np.all((tp >= 0.0) & (tp <= arena))
        t = env.steps[:, None, None] * env.config.dt_s
        want = triangle_wave(x0[None] + v[None] * t, arena[None, None])
        np.testing.assert_allclose(tp, want, rtol=0, atol=1e-6)
        longest = max(longest, int(env.steps.max()))
        # the static threat does not move
        np.testing.assert_array_equal(env.threat_pos[:, 0], [[900.0, 100.0]] * 2)
    assert longest >= 1


def test_moving_threats_reflect_over_a_long_episode():
    """A deterministic long episode: 1500 steps, two fast threats bouncing hundreds of times off
    all four walls while the UAV circles in the middle."""
    x0 = np.array([[10.0, 50.0], [100.0, 590.0]])
    v = np.array([[290.0, 0.0], [0.0, -170.0]])
    fm = _fast_threat_map([Threat(*x0[j], 1.0, *v[j]) for j in range(2)], (500.0, 300.0), 0.0)
    env = ManeuverVectorEnv(1, fm, max_steps=100_000)
    env.reset(seed=0)
    tp = []
    for _ in range(1500):
        _, _, term, trunc, info = env.step(np.array([[-1.0, 1.0]]))
        assert not (term[0] or trunc[0]), EVENT_NAMES[int(info["event"][0])]
        tp.append(env.threat_pos[0, 1:3].copy())
    tp = np.array(tp)
    assert np.all((tp >= 0) & (tp <= [1000.0, 600.0]))
    assert tp[:, 0, 0].min() < 150 and tp[:, 0, 0].max() > 850
    assert tp[:, 1, 1].min() < 90 and tp[:, 1, 1].max() > 510
    t = np.arange(1, 1501)[:, None, None]
    want = triangle_wave(x0[None] + v[None] * t, np.array([1000.0, 600.0]))
    np.testing.assert_allclose(tp, want, rtol=0, atol=1e-6)
    # velocities flip sign at each bounce and keep their magnitude
    np.testing.assert_allclose(np.abs(env.threat_vel[0, 1:3]), np.abs(v))


# ---------------------------------------------------------------------------------------------
# Determinism.


@settings(max_examples=25)
@given(seed=seeds, scenario=presets, actions=action_arrays(3, max_steps=60))
def test_same_seed_same_trajectory(seed, scenario, actions):
    a = ManeuverVectorEnv(3, scenario, seed=seed, max_steps=20)
    b = ManeuverVectorEnv(3, scenario, seed=seed, max_steps=20)
    oa, _ = a.reset()
    ob, _ = b.reset()
    np.testing.assert_array_equal(oa, ob)
    for x, y in zip(_step_all(a, actions), _step_all(b, actions), strict=True):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)
    # A different seed gives a different layout (so equality above is not vacuous).
    c = ManeuverVectorEnv(3, scenario, seed=seed + 1)
    oc, _ = c.reset()
    assert not np.array_equal(oa, oc)


def _single_episode_stream(scenario, seed, actions, **overrides):
    """Run ManeuverEnv seeded once with `seed`, resetting (unseeded) whenever an episode ends,
    and return what a NEXT_STEP vector env would report at each step."""
    env = ManeuverEnv(scenario, **overrides)
    obs, _ = env.reset(seed=seed)
    first = obs
    rows = []
    ended = False
    for a in actions:
        if ended:
            obs, _ = env.reset()
            rows.append((obs, 0.0, False, False, "none"))
            ended = False
            continue
        obs, r, term, trunc, info = env.step(a)
        rows.append((obs, r, term, trunc, info["event"]))
        ended = term or trunc
    return first, rows


@settings(max_examples=25)
@given(seed=seeds, scenario=presets, actions=action_arrays(1, min_steps=10, max_steps=80, bound=1.5))
def test_single_env_equals_sub_env_zero(seed, scenario, actions):
    """ManeuverEnv with seed s is sub-env 0 of the vector env with seed s, over several episodes."""
    first, rows = _single_episode_stream(scenario, seed, actions[:, 0], max_steps=15)
    vec = ManeuverVectorEnv(3, scenario, seed=seed, max_steps=15)
    obs, _ = vec.reset()
    np.testing.assert_array_equal(obs[0], first)
    other = np.random.default_rng(seed).uniform(-1, 1, (len(actions), 2, 2))
    for k, a in enumerate(actions[:, 0]):
        obs, rew, term, trunc, info = vec.step(np.vstack([a[None], other[k]]))
        s_obs, s_r, s_term, s_trunc, s_event = rows[k]
        np.testing.assert_array_equal(obs[0], s_obs)
        assert rew[0] == np.float32(s_r)
        assert bool(term[0]) == s_term and bool(trunc[0]) == s_trunc
        assert EVENT_NAMES[int(info["event"][0])] == s_event


@settings(max_examples=10)
@given(seed=st.integers(0, 10_000), actions=action_arrays(16, min_steps=12, max_steps=20))
def test_parallel_resets_match_single_envs(seed, actions):
    """With 16 sub-envs the layouts are drawn on a thread pool; sub-env i must still be the
    single env seeded with seed + i."""
    vec = ManeuverVectorEnv(16, "paper-15", seed=seed, max_steps=4)
    obs_v, _ = vec.reset()
    steps = [_step_all(vec, actions[k:k + 1])[0] for k in range(len(actions))]
    for i in range(16):
        first, rows = _single_episode_stream("paper-15", seed + i, actions[:, i], max_steps=4)
        np.testing.assert_array_equal(obs_v[i], first)
        for k, row in enumerate(rows):
            np.testing.assert_array_equal(steps[k][0][i], row[0])
            assert steps[k][1][i] == np.float32(row[1])


# ---------------------------------------------------------------------------------------------
# Reward.


weights = st.tuples(*[st.floats(-3, 3, allow_nan=False) for _ in range(5)])


@given(seed=seeds, scenario=presets, w=weights, actions=action_arrays(4, max_steps=80))
def test_reward_is_the_weighted_sum_of_its_terms(seed, scenario, w, actions):
    env = ManeuverVectorEnv(4, scenario, seed=seed, reward={"weights": w}, max_steps=30)
    assert env.config.reward.weight_vector() == tuple(w)  # a list of five: the former format, in term order
    env.reset()
    for a in actions:
        _, rew, _, _, info = env.step(a)
        terms = np.stack([info["reward_terms"][k].astype(np.float64) for k in TERM_NAMES], axis=1)
        want = terms @ np.array(w)
        np.testing.assert_allclose(rew, want, rtol=1e-5, atol=1e-4)


def test_default_weights_are_the_papers():
    assert WorldConfig().reward.weights == {"approach": 0.1, "safety": 0.2, "motion": 0.2, "threats": 0.3,
                                            "outcome": 0.2}
    assert WorldConfig().reward.weight_vector() == (0.1, 0.2, 0.2, 0.3, 0.2)
    assert TERM_NAMES == ("approach", "safety", "motion", "threats", "outcome")


@settings(max_examples=20)
@given(seed=seeds, actions=action_arrays(1, min_steps=5, max_steps=60))
def test_single_env_reward_is_weighted_sum(seed, actions):
    env = ManeuverEnv("paper-5")
    env.reset(seed=seed)
    w = np.array(env.config.reward.weight_vector())
    for a in actions[:, 0]:
        _, r, term, trunc, info = env.step(a)
        terms = np.array([info["reward_terms"][k] for k in TERM_NAMES])
        # The single env reports the batch's float32 reward as a Python float: exactly a float32 value.
        assert type(r) is float and float(np.float32(r)) == r
        # The terms are float32 roundings of the float64 terms the reward was summed from, and the
        # reward is itself rounded to float32: both within a few float32 ulps of the weighted sum.
        want = float(terms @ w)
        tol = 4 * np.finfo(np.float32).eps * (float(np.abs(terms * w).sum()) + abs(want)) + 1e-30
        assert abs(r - want) <= tol, (r, want, terms)
        if term or trunc:
            break
