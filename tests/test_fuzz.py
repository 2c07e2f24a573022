"""Fuzzing the two readers of user text, the scenario loader and ``--set``: random YAML trees and
values never give a traceback, only a valid result or a one-line UserError, in bounded time and
memory per input."""

from __future__ import annotations

import argparse
import json
import math
import time
import tracemalloc

import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

import hppo_uav.learners.baselines
import hppo_uav.learners.train  # noqa: F401
from hppo_uav.cli.train import config_from_args
from hppo_uav.errors import UserError
from hppo_uav.world.scenario import (
    MAX_THREATS,
    FixedMap,
    GeneratorSpec,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)

SECONDS_PER_INPUT = 3.0
BYTES_PER_INPUT = 64 * 2**20

NUMBER_TEXT = st.sampled_from(["1e3", "2e1", "-1e-4", "inf", "-inf", ".inf", ".nan", "nan", "1e400", "0x10", "1_000",
                               "9" * 5000, "1e", "", " 5 ", "true", "null", "~"])
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-(10**30), 10**30), st.floats(allow_nan=True),
                    st.floats(-2000, 2000), NUMBER_TEXT, st.text(max_size=20))
MAP_KEYS = ["kind", "name", "arena", "start", "target", "static_threats", "moving_threats", "x_m", "y_m",
            "radius_m", "vx_mps", "vy_mps", "heading_deg", "speed_mps", "length_m", "width_m"]
GEN_KEYS = ["start_box", "target_box", "radius_m", "threat_speed_mps", "start_clearance_m", "target_clearance_m",
            "heading_jitter_deg", "path_margin_m", "grid_cell_m", "max_threat_redraws", "max_draws"]
KEYS = st.one_of(st.sampled_from(MAP_KEYS + GEN_KEYS), st.text(max_size=8), st.integers(-3, 3))
TREES = st.recursive(SCALARS, lambda kids: st.one_of(st.lists(kids, max_size=5),
                                                      st.dictionaries(KEYS, kids, max_size=6)), max_leaves=30)


def _threat(moving: bool):
    keys = {"x_m": SCALARS | st.floats(0, 1000), "y_m": SCALARS | st.floats(0, 600),
            "radius_m": SCALARS | st.floats(1, 300)}
    if moving:
        keys.update(vx_mps=SCALARS, vy_mps=SCALARS)
    return st.fixed_dictionaries({}, optional=keys)


POINT = st.fixed_dictionaries({"x_m": st.floats(0, 1000) | SCALARS, "y_m": st.floats(0, 600) | SCALARS},
                              optional={"heading_deg": SCALARS, "speed_mps": SCALARS})
MAPS = st.fixed_dictionaries(
    {"kind": st.just("map"), "start": POINT, "target": POINT},
    optional={"arena": st.fixed_dictionaries({}, optional={"length_m": SCALARS, "width_m": SCALARS}),
              "static_threats": st.lists(_threat(False), max_size=6) | TREES,
              "moving_threats": st.lists(_threat(True), max_size=6) | TREES, "name": SCALARS, "extra": TREES})
GENERATORS = st.fixed_dictionaries(
    {"kind": st.just("generator")},
    optional={"static_threats": SCALARS | st.integers(0, 600), "moving_threats": SCALARS | st.integers(0, 600),
              "radius_m": st.lists(SCALARS, max_size=3), "threat_speed_mps": SCALARS,
              "start_box": st.dictionaries(st.sampled_from(["x_m", "y_m", "z"]), st.lists(SCALARS, max_size=3)),
              "grid_cell_m": SCALARS, "max_draws": SCALARS, "arena": TREES})
DOCUMENTS = st.one_of(MAPS, GENERATORS, TREES, st.dictionaries(st.sampled_from(["kind"]), TREES))


def _bounded(call):
    """Run call(); return its result, having checked the time and the memory it took."""
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        return call()
    finally:
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert elapsed < SECONDS_PER_INPUT, f"{elapsed:.1f} s for one input"
        assert peak < BYTES_PER_INPUT, f"{peak / 2**20:.0f} MiB for one input"


def _one_line(exc: UserError) -> None:
    assert "\n" not in str(exc) and len(str(exc)) < 2000, str(exc)


@settings(max_examples=150)
@given(doc=DOCUMENTS)
def test_scenario_loader_on_random_yaml_trees(doc, tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz") / "s.yaml"
    path.write_text(yaml.safe_dump(doc, allow_unicode=True))
    try:
        scenario = _bounded(lambda: load_scenario(path))
    except UserError as exc:
        _one_line(exc)
        return
    assert isinstance(scenario, (FixedMap, GeneratorSpec))
    assert scenario.n_threats <= 2 * MAX_THREATS
    assert scenario_from_dict(scenario_to_dict(scenario)) == scenario
    if isinstance(scenario, FixedMap):
        arena = scenario.arena
        for x, y in (scenario.start_xy_m, scenario.target_xy_m):
            assert 0 <= x <= arena.length_m and 0 <= y <= arena.width_m
        assert all(math.isfinite(v) for t in scenario.moving_threats for v in (t.vx_mps, t.vy_mps))


@settings(max_examples=60)
@given(text=st.one_of(st.text(max_size=200), st.binary(max_size=200).map(lambda b: b.decode("latin-1")),
                      st.sampled_from(["[" * 5000, "a: &a [*a, *a]\nkind: *a", "kind: map\nstart: " + "{a: " * 3000,
                                       "\t\x00", "kind: !!python/object:os.system x"])))
def test_scenario_loader_on_random_text(text, tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz") / "s.yaml"
    path.write_text(text, errors="surrogateescape")
    try:
        _bounded(lambda: load_scenario(path))
    except UserError as exc:
        _one_line(exc)


SET_KEYS = st.one_of(
    st.sampled_from(["world.max_speed_mps", "world.n_rays", "world.observation", "world.variant",
                     "world.reward.weights",
                     "world.reward", "world", "low.learning_rate", "low.hidden", "low.activation", "low.target_kl",
                     "high.gamma", "num_envs", "num_steps", "seed", "total_steps", "norm_reward", "subgoals.interval",
                     "checkpoint_every", "low", "a..b", ".", "world.nonsense", "env_id"]),
    st.text(max_size=12))
SET_VALUES = st.one_of(NUMBER_TEXT, st.text(max_size=30), st.integers(-(10**25), 10**25).map(str),
                       st.floats().map(repr), st.lists(st.integers(-3, 300), max_size=4).map(str),
                       st.sampled_from(["[a]", "{x: 1}", "&a [*a]", "[" * 3000, "!!python/name:os.system", "rich",
                                        "paper", "relu", "true", "[1, 2, 3, 4, 5]", "[1e-1, 2e-1, .inf, 1, 1]"]))


@settings(max_examples=150)
@given(items=st.lists(st.tuples(SET_KEYS, SET_VALUES), min_size=1, max_size=4), algo=st.sampled_from(["hppo", "ppo",
                                                                                                      "sac"]))
def test_set_parser_on_random_keys_and_values(items, algo):
    ns = argparse.Namespace(config=None, algo=algo, scenario="paper-5", seed=0, steps=1000,
                            set=[f"{k}={v}" for k, v in items])
    try:
        cfg = _bounded(lambda: config_from_args(ns))
    except UserError as exc:
        _one_line(exc)
        return
    data = cfg.to_dict()
    json.dumps(data, allow_nan=False)  # every value a plain, finite JSON value
    assert type(cfg).from_dict(data, "again") == cfg  # what config.json holds reads back the same
