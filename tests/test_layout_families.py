"""Structured layout families (walls, corridor, crossing traffic, small clutter), mixtures and the
curriculum: every layout solvable (shapely as the oracle), each family's geometry checked by plain
analytic geometry, the mixture's shares, and the curriculum's stages in a training run."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import LineString, Point
from tests.test_scenarios import connected, free_space, guaranteed

from hppo_uav import ManeuverVectorEnv
from hppo_uav.errors import UserError
from hppo_uav.learners.curriculum import Curriculum
from hppo_uav.world.scenario import (
    PRESETS,
    load_scenario,
    map_is_solvable,
    mixture,
    sample_map,
    save_scenario,
    scenario_from_dict,
)

SEEDS = 15


@pytest.mark.parametrize("preset", ["walls", "corridor", "crossing-traffic", "clutter-small", "mixed"])
def test_structured_layouts_are_solvable(preset, oracle_cases):
    spec = PRESETS[preset]
    for seed in range(SEEDS):
        m = sample_map(spec, seed)
        assert 0 < m.n_threats <= spec.n_threats
        for t in m.static_threats + m.moving_threats:
            assert Point(t.x_m, t.y_m).distance(Point(m.start_xy_m)) - t.radius_m >= spec.start_clearance_m - 1e-9
            assert Point(t.x_m, t.y_m).distance(Point(m.target_xy_m)) - t.radius_m >= spec.target_clearance_m - 1e-9
            assert 0 <= t.x_m <= spec.arena.length_m and 0 <= t.y_m <= spec.arena.width_m
        free = free_space(m, guaranteed(spec.path_margin_m, spec.grid_cell_m))
        assert connected(free, m.start_xy_m, m.target_xy_m), f"{preset} seed {seed}: no free path"
        assert map_is_solvable(m)
    oracle_cases[f"structured layouts vs shapely ({preset})"] += SEEDS


def _free_runs(m, x: float, ay: float) -> list[tuple[float, float]]:
    """The free intervals of the vertical line at x between the circles of m (their chords)."""
    blocked = []
    for t in m.static_threats:
        h2 = t.radius_m**2 - (t.x_m - x) ** 2
        if h2 > 0:
            blocked.append((t.y_m - math.sqrt(h2), t.y_m + math.sqrt(h2)))
    runs, y = [], 0.0
    for lo, hi in sorted(blocked):
        if lo > y:
            runs.append((y, lo))
        y = max(y, hi)
    if y < ay:
        runs.append((y, ay))
    return runs


def test_an_upright_wall_has_its_gap_and_the_far_gap_lies_away_from_the_route():
    base = PRESETS["walls"]
    for far in (0.0, 1.0):
        spec = dataclasses.replace(base, n_moving=0, wall_count=(1, 1), gap_count=(1, 1), wall_tilt_deg=0.0,
                                   far_gap_share=far)
        for seed in range(12):
            m = sample_map(spec, seed)
            x = m.static_threats[0].x_m
            assert all(t.x_m == pytest.approx(x) for t in m.static_threats)  # one upright wall
            runs = _free_runs(m, x, 600.0)
            assert len(runs) == 1, runs  # closed but for its one gap
            lo, hi = runs[0]
            assert hi - lo >= spec.gap_width_m[0] - 1e-6
            if far:  # against the border on the side away from where the straight route crosses
                (sx, sy), (tx, ty) = m.start_xy_m, m.target_xy_m
                y_route = sy + (ty - sy) * (x - sx) / (tx - sx)
                assert (lo == 0.0 and y_route > 300.0) or (hi == 600.0 and y_route <= 300.0)


def test_the_corridor_is_the_only_way_through_its_wall():
    spec = dataclasses.replace(PRESETS["corridor"], n_static=0, n_moving=0)
    for seed in range(20):
        m = sample_map(spec, seed)
        xs = [t.x_m for t in m.static_threats]
        wall_x = max(set(xs), key=xs.count)  # the wall: the most circles on one vertical line
        runs = _free_runs(m, wall_x, 600.0)
        assert len(runs) == 1
        lo, hi = runs[0]
        assert spec.corridor_width_m[0] - 1e-6 <= hi - lo
        mid = 0.5 * (lo + hi)
        rows_end = max(xs)
        for x in np.linspace(wall_x + 1.0, rows_end, 7):  # behind the wall the channel stays open ...
            runs_here = _free_runs(m, float(x), 600.0)
            channel = [r for r in runs_here if r[0] < mid < r[1]]
            assert len(channel) == 1 and channel[0][1] - channel[0][0] >= spec.corridor_width_m[0] - 1e-6
            assert channel[0][0] > 0.0 and channel[0][1] < 600.0  # ... and walled on both sides


def test_crossing_threats_cross_the_route_about_when_the_uav_gets_there():
    spec = PRESETS["crossing-traffic"]
    v0 = 10.0
    for seed in range(SEEDS):
        m = sample_map(spec, seed)
        assert len(m.moving_threats) == spec.n_moving and len(m.static_threats) == spec.n_static
        route = LineString([m.start_xy_m, m.target_xy_m])
        for t in m.moving_threats:
            assert math.hypot(t.vx_mps, t.vy_mps) == pytest.approx(spec.threat_speed_mps)
            # its straight path until it leaves the arena (no reflection before it crosses)
            path = LineString([(t.x_m, t.y_m), (t.x_m + 1000 * t.vx_mps, t.y_m + 1000 * t.vy_mps)])
            hit = route.intersection(path)
            assert isinstance(hit, Point), f"seed {seed}: a crossing threat misses the route"
            f = route.project(hit) / route.length
            assert 0.2 - 1e-9 <= f <= 0.8 + 1e-9
            t_cross = math.dist((t.x_m, t.y_m), (hit.x, hit.y)) / spec.threat_speed_mps
            t_uav = f * route.length / v0
            assert 0.7 - 1e-6 <= t_cross / t_uav <= 1.3 + 1e-6


def test_the_mixture_picks_members_by_their_shares_and_paper_members_stay_paper():
    env = ManeuverVectorEnv(7 * 60, "mixed", seed=3)
    env.reset()
    counts = np.bincount(env.layout_member, minlength=7)
    n = env.num_envs
    assert all(abs(c - n / 7) < 4 * math.sqrt(n / 7 * 6 / 7) for c in counts), counts  # 4 sigma
    leaves = [leaf for leaf, _ in PRESETS["mixed"].leaves()]
    for i in range(n):
        leaf = leaves[env.layout_member[i]]
        used = int((env.threat_radius[i] > 0).sum())
        if leaf.family == "random":
            assert used == leaf.n_threats
            lo, hi = leaf.radius_range_m
            assert ((env.threat_radius[i, :used] >= lo) & (env.threat_radius[i, :used] <= hi)).all()
        assert (env.threat_radius[i, used:] == 0).all()


def test_generator_weights_change_between_resets_without_a_new_env():
    env = ManeuverVectorEnv(16, "mixed", seed=0)
    env.reset()
    walls = [leaf.name for leaf, _ in PRESETS["mixed"].leaves()].index("walls")
    env.set_generator_weights([1.0 if j == walls else 0.0 for j in range(7)])
    env.reset(options={"reset_mask": np.ones(16, dtype=bool)})
    assert (env.layout_member == walls).all()
    assert ((env.threat_radius > 0).sum(axis=1) > 5).all()  # a wall takes many circles
    with pytest.raises(UserError, match="generator weights must be 7 numbers"):
        env.set_generator_weights([1.0, 2.0])
    with pytest.raises(UserError, match="fixed map"):
        ManeuverVectorEnv(1, sample_map(PRESETS["walls"], 0)).set_generator_weights([1.0])


def test_a_plain_generator_draws_no_extra_number():
    """The paper presets' layouts are those of draw_layouts itself (the digests of tests/test_engine.py);
    one of the mixture's members with all the weight draws the same layouts after one number."""
    plain = ManeuverVectorEnv(4, "paper-10", seed=11)
    plain.reset()
    m = sample_map(PRESETS["paper-10"], 11)
    np.testing.assert_array_equal(plain.threat_pos[0], [[t.x_m, t.y_m] for t in m.static_threats + m.moving_threats])


@pytest.mark.parametrize("name", ["walls", "corridor", "crossing-traffic", "clutter-small", "mixed"])
def test_new_presets_round_trip_through_yaml(name, tmp_path):
    save_scenario(PRESETS[name], tmp_path / "s.yaml")
    assert load_scenario(str(tmp_path / "s.yaml")) == PRESETS[name]


@pytest.mark.parametrize("data, fragment", [
    ({"family": "maze"}, "family: must be one of random, walls, corridor, crossing"),
    ({"wall_count": [1, 2]}, "wall_count: belongs to a structured family"),
    ({"family": "walls", "wall_count": [0, 2]}, "wall_count: must be at least 1"),
    ({"family": "walls", "gap_count": [1, 9]}, "gap_count: must lie within [0, 8]"),
    ({"family": "walls", "wall_count": [1.5, 2]}, "wall_count: must be a pair of whole numbers"),
    ({"family": "walls", "wall_radius_m": [1, 2], "wall_count": [1, 16]}, "more than 500"),
    ({"family": "corridor", "polygons": 3, "static_threats": 0, "moving_threats": 0}, "cannot go with polygons"),
    ({"mix": []}, "mix: must be a non-empty list"),
    ({"mix": [{"scenario": "nowhere"}]}, "mix[0].scenario: must be a preset name"),
    ({"mix": [{"scenario": "clutter-12"}]}, "draws polygons"),
    ({"mix": [{"scenario": "paper-5", "weight": -1}]}, "mix[0].weight: must be >= 0"),
    ({"mix": [{"scenario": "paper-5", "weight": 0}]}, "not all 0"),
    ({"mix": [{"scenario": "paper-5"}], "static_threats": 3}, "static_threats: is not a known field"),
])
def test_bad_family_and_mixture_fields_name_the_field(data, fragment):
    with pytest.raises(UserError) as err:
        scenario_from_dict({"kind": "generator", **data}, where="f.yaml")
    assert fragment in str(err.value) and "\n" not in str(err.value)


def test_curriculum_stages_and_their_shares():
    c = Curriculum.parse("paper-5:0.3,paper-10:0.3,paper-15")
    assert [s.name for s in c.stages] == ["paper-5", "paper-10", "paper-15"]
    assert c.ends == pytest.approx((0.3, 0.6, 1.0))
    assert [c.stage_at(f) for f in (0.0, 0.29, 0.3, 0.59, 0.6, 0.99, 1.0)] == [0, 0, 1, 1, 2, 2, 2]
    mixed = Curriculum.parse("paper-5:0.5,mixed:0.5")
    assert len(mixed.weights(1)) == 8 and mixed.weights(0) == [1.0] + [0.0] * 7
    assert mixed.weights(1)[1:] == pytest.approx([1 / 7] * 7)
    assert mixture("x", [PRESETS["paper-5"], PRESETS["paper-15"]]).n_threats == 15


@pytest.mark.parametrize("text, fragment", [
    ("", "expected SCENARIO:SHARE"),
    ("paper-5,paper-10", "stage 1 ('paper-5') needs a share"),
    ("paper-5:0.7,paper-10:0.6", "add up to 1.3"),
    ("paper-5:1.0,paper-10", "leaving nothing for the last"),
    ("paper-5:x,paper-10", "share 'x' is not a number"),
    ("paper-5:-0.1,paper-10", "share must lie in (0, 1]"),
    ("paper-5:0.5,,paper-10", "expected SCENARIO:SHARE"),
    ("paper-5:0.5,nowhere", "unknown scenario 'nowhere'"),
    ("paper-5:0.5,clutter-12", "draws polygons"),
])
def test_bad_curriculum_text_is_a_one_line_error(text, fragment):
    with pytest.raises(UserError) as err:
        Curriculum.parse(text).spec()
    assert fragment in str(err.value) and "\n" not in str(err.value)


def test_training_moves_through_the_stages(tmp_path):
    from hppo_uav.learners.ppo import PPOConfig
    from hppo_uav.learners.train import TrainConfig, Trainer

    named = str(Path(__file__).parent.parent / "scenarios" / "dense-20.yaml")
    cfg = TrainConfig(algo="ppo", scenario=named, curriculum="paper-5:0.5,walls", total_steps=8 * 40 * 4,
                      num_envs=8, num_steps=40, low=PPOConfig(hidden=(16, 16), update_epochs=1))
    trainer = Trainer(cfg, tmp_path)
    seen: list[tuple[int, set]] = []
    trainer.run(lambda step, row: seen.append((int(row["charts/curriculum_stage"]),
                                               set(trainer.env.layout_member.tolist()))))
    assert [stage for stage, _ in seen] == [0, 0, 1, 1]
    assert seen[1][1] == {0}  # paper-5 only during the first stage
    assert 1 in seen[-1][1]  # walls appear once the second stage begins (episodes end and reset)
    assert trainer.env.threat_radius.shape[1] == PRESETS["walls"].n_threats
    # the policy keeps the scenario that names the run (evaluate RUN flies it), not the stages' mixture
    meta = json.loads((tmp_path / "policy.json").read_text())
    assert scenario_from_dict(meta["scenario_map"]) == load_scenario(named)


def test_a_bad_curriculum_on_the_command_line_is_one_line_and_writes_nothing(tmp_path, capsys):
    from hppo_uav.cli import main

    out = tmp_path / "run"
    for text, fragment in (("paper-5:x,walls", "share 'x' is not a number"), ("paper-5:0.5,maze", "unknown scenario"),
                           (str(Path(__file__).parent.parent / "scenarios" / "crossing.yaml"), "is a fixed map")):
        assert main(["train", "--algo", "ppo", "--steps", "256", "--out", str(out), "--set", f"curriculum={text}"]) == 2
        err = capsys.readouterr().err
        assert fragment in err and err.count("\n") == 1, err
    assert not out.exists()


def test_a_gymnasium_task_trains_without_a_curriculum_and_refuses_one(tmp_path):
    from hppo_uav.learners.ppo import PPOConfig
    from hppo_uav.learners.train import TrainConfig, Trainer

    small = PPOConfig(hidden=(8, 8), update_epochs=1)
    row = Trainer(TrainConfig(algo="ppo", env_id="Pendulum-v1", total_steps=64, num_envs=2, num_steps=32, low=small),
                  tmp_path / "pendulum").run()
    assert "charts/curriculum_stage" not in row and row["global_step"] == 64
    with pytest.raises(UserError, match="curriculum draws UAV layouts"):
        TrainConfig(algo="ppo", env_id="Pendulum-v1", curriculum="paper-5").check()


def test_a_curriculum_run_resumed_across_a_stage_change_gives_the_same_policy(tmp_path):
    from safetensors.numpy import load_file

    from hppo_uav.learners.ppo import PPOConfig
    from hppo_uav.learners.train import Interrupted, TrainConfig, Trainer

    cfg = TrainConfig(algo="ppo", scenario="mixed", curriculum="paper-5:0.5,walls", total_steps=4 * 8 * 30, seed=3,
                      num_envs=8, num_steps=30, low=PPOConfig(hidden=(16, 16), update_epochs=1), torch_threads=1)
    Trainer(cfg, tmp_path / "whole").run()
    first = Trainer(cfg, tmp_path / "cut")

    def stop_after_the_first_stage(step, row):
        if step == 2 * 8 * 30:
            first.stop_requested = True

    with pytest.raises(Interrupted):
        first.run(stop_after_the_first_stage)
    Trainer(cfg, tmp_path / "cut", resume=True).run()
    whole, cut = (load_file(str(tmp_path / name / "policy.safetensors")) for name in ("whole", "cut"))
    assert whole.keys() == cut.keys() and all(np.array_equal(whole[k], cut[k]) for k in whole)
