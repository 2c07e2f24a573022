"""The full-knowledge planner as a ceiling: its distance field against shapely, its proofs of
unsolvable, the maze maps, and the scenarios other controllers fly (tests/test_baselines.py checks
that every plan flies through the simulator exactly as planned)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, box

from hppo_uav.cli.demo import shipped_policy
from hppo_uav.controllers.greedy import GreedyAvoidController
from hppo_uav.controllers.planner import Planner, PlannerConfig, PlannerController, _blocked_cells, _no_polygons
from hppo_uav.envs.single import ManeuverEnv
from hppo_uav.evaluation import TEST_SEED_BASE
from hppo_uav.learners.policy import TrainedPolicy
from hppo_uav.rollout import fly
from hppo_uav.world.scenario import FixedMap, Threat, load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
FIXED_MAPS = sorted(p for p in SCENARIOS.glob("*.yaml") if isinstance(load_scenario(p), FixedMap))
MAZES = [p for p in FIXED_MAPS if p.stem.startswith("maze-") or p.stem == "floor-gap"]


def _planner(env: ManeuverEnv) -> Planner:
    return Planner(env.config, (env.scenario.arena.length_m, env.scenario.arena.width_m))


def _static(m: FixedMap) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([[t.x_m, t.y_m] for t in m.static_threats], np.float64),
            np.array([t.radius_m for t in m.static_threats], np.float64))


def test_the_maze_family_is_there():
    assert {p.stem for p in MAZES} >= {"floor-gap", "maze-narrow-gap", "maze-far-gap", "maze-slalom",
                                       "maze-u-trap", "maze-dead-end"}


def test_blocked_cells_lie_inside_the_union_of_the_threats_and_close_its_junctions():
    """Oracle: shapely's union of the circles. Every blocked cell lies inside it, and the wall of
    overlapping circles of the floor-gap map is closed along its whole length (no cell of the wall's
    column between its first and last circle is free)."""
    m = load_scenario(SCENARIOS / "floor-gap.yaml")
    pos, rad = _static(m)
    cell = 10.0
    nx, ny = 101, 61
    blocked = _blocked_cells(pos, rad, *_no_polygons(), 0.0, cell, nx, ny, 1000.0, 600.0)
    union = shapely.union_all([Point(x, y).buffer(r, quad_segs=64) for (x, y), r in zip(pos, rad, strict=True)])
    shrunk = union.buffer(-0.2)  # the polygon's chords lie inside the circles: allow for them
    arena = box(0, 0, 1000, 600)
    for a, b in zip(*np.nonzero(blocked), strict=True):
        in_arena = box(a * cell, b * cell, (a + 1) * cell, (b + 1) * cell).intersection(arena)
        assert in_arena.is_empty or in_arena.area == 0 or shrunk.buffer(0.2 + 1e-6).contains(in_arena)
    column = blocked[int(430 / cell)]
    first, last = int(178 / cell), int(598 / cell)
    assert column[first:last + 1].all(), "the junctions between overlapping circles do not leak"


def test_the_field_sees_the_wall_of_the_floor_gap_map():
    """Behind the wall the way round through the gap at the floor is about 800 m; the straight line
    gives 580 m. The field is a lower bound that sees most of the detour."""
    env = ManeuverEnv(str(SCENARIOS / "floor-gap.yaml"))
    env.reset()
    pos, rad = _static(env.scenario)
    field = _planner(env).distance_field(env.scenario.target_xy_m, pos, rad)
    straight = math.dist((380.0, 300.0), env.scenario.target_xy_m) - env.config.arrival_radius_m
    assert 700.0 < field[38, 30] < 820.0 and field[38, 30] > straight + 100.0


@pytest.mark.parametrize("path", MAZES + [p for p in FIXED_MAPS if p not in MAZES], ids=lambda p: p.stem)
def test_the_planner_solves_every_fixed_map_and_flies_it(path):
    env = ManeuverEnv(str(path))
    ctl = PlannerController(env)
    flight = fly(env, ctl)
    assert ctl.plans[0].status == "solved" and flight.event == "arrival"


def test_the_planner_waits_while_a_moving_threat_covers_the_target():
    """scenarios/moving-threat-covers-target.yaml: a moving threat drifts across the target and
    covers the whole arrival circle from step 25 to 125. The time-free search alone (no tree) finds no plan
    (its keys prune loitering in place); the planner's plan loiters far longer than the 460 m
    straight flight takes (31 s at V_max) and flies through the simulator to the target, its
    outcome set by the expansion budgets, not the clock."""
    env = ManeuverEnv(str(SCENARIOS / "moving-threat-covers-target.yaml"))
    time_free = PlannerController(env, PlannerConfig(searches=PlannerConfig().searches[:1], tree_extensions=0))
    fly(env, time_free)
    assert time_free.plans[0].status == "not found"
    ctl = PlannerController(env)
    flight = fly(env, ctl)
    plan = ctl.plans[0]
    assert plan.status == "solved" and flight.event == "arrival" and not plan.clock_stopped
    assert plan.time_s > 100.0 and len(flight.positions_m) - 1 == len(plan.actions)


def test_where_the_reactive_controller_or_the_shipped_policy_arrives_the_planner_does():
    """A fixed set: the first ten paper-15 test scenarios and every fixed map of scenarios/."""
    policy = TrainedPolicy.load(shipped_policy("paper-15"))
    cases = [("paper-15", TEST_SEED_BASE + j) for j in range(10)] + [(str(p), None) for p in FIXED_MAPS]
    others_arrived = 0
    for scenario, seed in cases:
        env = ManeuverEnv(scenario, config=policy.world)
        others = [fly(env, GreedyAvoidController(env.config), seed=seed).event, fly(env, policy, seed=seed).event]
        planner = PlannerController(env)
        flight = fly(env, planner, seed=seed)
        if "arrival" in others:
            others_arrived += 1
            assert planner.plans[0].found and flight.event == "arrival", (scenario, seed, others)
    assert others_arrived >= 8


def _committed_arrivals(preset: str, j: int) -> list[str]:
    """The committed runs (results/paper-first-defaults/records) that arrive on test scenario j of a preset."""
    records = Path(__file__).resolve().parents[1] / "results" / "paper-first-defaults" / "records"
    out = []
    for path in sorted(records.glob(f"*-{preset}*/eval.json")):
        r = json.loads(path.read_text())
        if r["scenario"] == preset and "vmax" not in path.parent.name and r["per_episode"]["event"][j] == "arrival":
            out.append(path.parent.name)
    return out


@pytest.mark.parametrize("preset,j", [("paper-10", 702), ("paper-15", 513)])
def test_where_committed_runs_arrive_and_the_searches_found_nothing_the_planner_arrives(preset, j):
    """Two scenarios of the fixed set the planner once had no plan for, while committed runs (the
    oracle: their records) arrive: its plan now flies to the target."""
    assert _committed_arrivals(preset, j)
    env = ManeuverEnv(preset)
    ctl = PlannerController(env)
    flight = fly(env, ctl, seed=TEST_SEED_BASE + j)
    assert ctl.plans[0].found and flight.event == "arrival"


def test_the_tree_finds_the_gap_between_moving_threats_that_the_searches_miss():
    """paper-5 test scenario 734: large moving threats close the way for a while; the hybrid A*
    searches find no plan, committed runs arrive (their records are the oracle that a way exists).
    The space-time tree's plan flies through the simulator to the target with its planned length,
    and planning again gives the same actions."""
    assert _committed_arrivals("paper-5", 734)
    env = ManeuverEnv("paper-5")
    env.reset(seed=TEST_SEED_BASE + 734)
    searches = Planner(env.config, (1000.0, 600.0), PlannerConfig(tree_extensions=0)).plan_env(env)
    assert searches.status == "not found" and searches.method == ""
    planner = _planner(env)
    plan = planner.plan_env(env)
    assert plan.status == "solved" and plan.method == "tree" and not plan.clock_stopped
    np.testing.assert_array_equal(planner.plan_env(env).actions, plan.actions)
    length = 0.0
    for action in plan.actions:
        before = env.batch.pos[0].copy()
        _, _, terminated, truncated, info = env.step(action)
        length += float(np.hypot(*(env.batch.pos[0] - before)))
        if terminated or truncated:
            break
    assert info["event"] == "arrival" and int(env.batch.steps[0]) == len(plan.actions)
    assert length == pytest.approx(plan.length_m, rel=1e-9)


def test_without_a_plan_the_controller_flies_the_fallback_that_lasts_longer():
    """paper-15 test scenario 972 with small budgets, so there is no plan: the reactive controller
    alone (flown by ``fly``, the oracle) collides; the controller, which tried its fallbacks in a
    copy of the env, flies the one that survives longer, so its flight lasts at least as long."""
    env = ManeuverEnv("paper-15")
    seed = TEST_SEED_BASE + 972
    reactive = fly(env, GreedyAvoidController(env.config), seed=seed)
    assert reactive.event != "arrival"
    ctl = PlannerController(env, PlannerConfig(searches=((1.5, 200, False, 10.0),), tree_extensions=2000,
                                               tree_restarts=1))
    flight = fly(env, ctl, seed=seed)
    assert ctl.plans[0].status == "not found" and len(ctl.plans[0].fallback) > 0
    assert ctl.fallbacks == ["branch"] and len(flight.positions_m) > len(reactive.positions_m)
    assert ctl.fallback_arrives == [flight.event == "arrival"]
    summary = ctl.summary()
    assert summary["fallbacks"] == {"reactive": 0, "branch": 1} and summary["fallback"] == ["branch"]


def test_a_closed_wall_and_a_start_inside_a_threat_are_proved_unsolvable():
    """Oracle: shapely says the arena less the wall falls apart into two pieces, start and target
    in different ones."""
    wall = tuple(Threat(500.0, y, 38.0) for y in np.arange(0.0, 601.0, 60.0))
    m = FixedMap(start_xy_m=(50.0, 300.0), target_xy_m=(950.0, 300.0), static_threats=wall)
    free = box(0, 0, 1000, 600).difference(shapely.union_all([Point(t.x_m, t.y_m).buffer(t.radius_m) for t in wall]))
    assert free.geom_type == "MultiPolygon" and not any(
        g.contains(Point(m.start_xy_m)) and g.contains(Point(m.target_xy_m)) for g in free.geoms)
    env = ManeuverEnv(m)
    env.reset()
    plan = _planner(env).plan_env(env)
    assert (plan.status, plan.reason) == ("unsolvable", "disconnected") and plan.expansions == 0
    inside = ManeuverEnv(FixedMap(start_xy_m=(50.0, 300.0), target_xy_m=(950.0, 300.0),
                                  static_threats=(Threat(60.0, 300.0, 30.0),)))
    inside.reset()
    plan = _planner(inside).plan_env(inside)
    assert (plan.status, plan.reason) == ("unsolvable", "start inside a threat")


def test_without_a_plan_the_controller_flies_the_reactive_controller():
    wall = tuple(Threat(500.0, y, 38.0) for y in np.arange(0.0, 601.0, 60.0))
    env = ManeuverEnv(FixedMap(start_xy_m=(50.0, 300.0), target_xy_m=(950.0, 300.0), static_threats=wall))
    ctl = PlannerController(env)
    reactive = GreedyAvoidController(env.config)
    obs, _ = env.reset()
    ctl.reset()
    for _ in range(20):
        action = ctl(obs[None, :])
        np.testing.assert_array_equal(action, reactive(obs[None, :]))
        obs, _, terminated, truncated, _ = env.step(action[0])
        if terminated or truncated:
            break
    assert ctl.plans[0].status == "unsolvable"
    assert ctl.summary()["outcomes"] == {"solved": 0, "unsolvable": 1, "not found": 0}


def test_replanning_from_a_mid_flight_state_reaches_the_target():
    """The teacher's query: plan from where the reactive controller has flown the UAV, with the
    threats moved on; the plan flies from there to the target."""
    env = ManeuverEnv("paper-10")
    planner = _planner(env)
    reactive = GreedyAvoidController(env.config)
    for seed in range(TEST_SEED_BASE, TEST_SEED_BASE + 10):  # the first scenario the reactive flight lasts 40 s in
        obs, _ = env.reset(seed=seed)
        for _ in range(40):
            obs, _, terminated, truncated, _ = env.step(reactive(obs[None, :])[0])
            if terminated or truncated:
                break
        else:
            break
    step = int(env.batch.steps[0])
    assert step == 40
    plan = planner.plan_env(env)
    assert plan.found
    for action in plan.actions:
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert info["event"] == "arrival" and len(plan.actions) == int(env.batch.steps[0]) - step


def test_a_verified_generator_keeps_only_layouts_the_planner_solves():
    import dataclasses

    from hppo_uav.world.scenario import PRESETS, scenario_from_dict, scenario_to_dict

    spec = dataclasses.replace(PRESETS["paper-15"], verified=True, name="paper-15-verified")
    assert scenario_from_dict(scenario_to_dict(spec)) == spec
    plain, verified = ManeuverEnv("paper-15"), ManeuverEnv(spec)
    planner = _planner(plain)
    seed = TEST_SEED_BASE + 923  # a layout of paper-15 the planner has no plan for
    plain.reset(seed=seed)
    assert not planner.plan_env(plain).found
    verified.reset(seed=seed)
    assert not np.array_equal(verified.batch.threat_pos, plain.batch.threat_pos), "the unsolved layout was drawn again"
    assert planner.plan_env(verified).found
    plain.reset(seed=seed + 1)
    verified.reset(seed=seed + 1)  # a layout the planner solves is kept as drawn
    np.testing.assert_array_equal(verified.batch.threat_pos, plain.batch.threat_pos)


def test_verified_in_a_scenario_file_must_be_a_boolean(tmp_path):
    from hppo_uav.errors import UserError

    path = tmp_path / "g.yaml"
    path.write_text("kind: generator\nverified: yes please\n")
    with pytest.raises(UserError, match="verified"):
        load_scenario(path)
    path.write_text("kind: generator\nverified: true\n")
    assert load_scenario(path).verified
