"""Scenarios: fixed maps and the random generator of paper section 5, with presets and YAML files.

A scenario is either a ``FixedMap`` (one arena, start, target and threat layout, replayed at every
reset) or a ``GeneratorSpec`` (a new random layout at every reset). Generated layouts are always
solvable: every threat keeps the start and the target clear by a margin (a threat that does not is
redrawn), and a 4-connected path of grid cells whose centres keep R + margin from every threat at
t = 0 must join start and target, or the whole draw is rejected and drawn again.

The file format is documented in ``docs/scenarios.md``; ``load_scenario`` reads it safely and names
the field of any malformed entry.

Three modules: ``spec`` (the types, limits and presets), ``draw`` (the compiled generator and the
path check) and ``files`` (YAML in and out); this package names what the rest of hppo-uav uses.
"""

from hppo_uav.world.scenario.draw import (
    GeneratorDraws,
    draw_layouts,
    map_is_solvable,
    map_polygon_arrays,
    pack_generator,
    path_exists,
    rejection_stats,
    sample_map,
)
from hppo_uav.world.scenario.files import (
    load_scenario,
    save_scenario,
    scenario_from_dict,
    scenario_to_dict,
    show,
)
from hppo_uav.world.scenario.spec import (
    MAX_ARENA_M,
    MAX_THREATS,
    PRESETS,
    Arena,
    FixedMap,
    GeneratorSpec,
    PolygonThreat,
    Scenario,
    Threat,
    mixture,
)

__all__ = [
    "MAX_ARENA_M",
    "MAX_THREATS",
    "PRESETS",
    "Arena",
    "FixedMap",
    "GeneratorDraws",
    "GeneratorSpec",
    "PolygonThreat",
    "Scenario",
    "Threat",
    "draw_layouts",
    "load_scenario",
    "map_is_solvable",
    "map_polygon_arrays",
    "mixture",
    "pack_generator",
    "path_exists",
    "rejection_stats",
    "sample_map",
    "save_scenario",
    "scenario_from_dict",
    "scenario_to_dict",
    "show",
]
