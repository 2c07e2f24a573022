"""``hppo-uav scenario stats|sample|check|import-geojson``: generate, inspect and check scenarios."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from hppo_uav.cli.common import (
    positive,
    writable_dir,
)
from hppo_uav.errors import UserError


def run(args: argparse.Namespace) -> int:
    from hppo_uav.world.scenario import (
        PRESETS,
        FixedMap,
        GeneratorSpec,
        load_scenario,
        map_is_solvable,
        rejection_stats,
        sample_map,
        save_scenario,
    )

    if args.scenario_command == "stats":
        from rich.console import Console
        from rich.table import Table

        draws = positive(args.draws, "--draws")
        names = args.scenario or list(PRESETS)
        rows = []
        for name in names:
            spec = load_scenario(name)
            if not isinstance(spec, GeneratorSpec):
                raise UserError(f"--scenario {name}: is a fixed map, not a generator")
            rows.append({"scenario": spec.name, **rejection_stats(spec, draws, seed=args.seed)})
        if args.json:
            print(json.dumps(rows, indent=2))
            return 0
        table = Table(title=f"Generated layouts rejected by the solvability check ({draws} accepted each, "
                            f"seed {args.seed})")
        for col in ("scenario", "draws", "rejected share (95% CI)", "threat redraws / layout"):
            table.add_column(col, justify="right")
        for row in rows:
            lo, hi = row["rejected_share_ci95"]
            table.add_row(row["scenario"], str(row["draws"]),
                          f"{100 * row['rejected_share']:.1f} % ({100 * lo:.1f}-{100 * hi:.1f})",
                          f"{row['threat_redraws_per_scenario']:.2f}")
        Console().print(table)
        return 0
    if args.scenario_command == "sample":
        spec = load_scenario(args.scenario)
        if not isinstance(spec, GeneratorSpec):
            raise UserError(f"--scenario {args.scenario}: is a fixed map, not a generator")
        out = Path(args.out)
        if out.suffix.lower() not in (".yaml", ".yml"):
            raise UserError(f"--out {out}: must end in .yaml or .yml")
        if out.exists() and not args.force:
            raise UserError(f"--out {out}: exists; pass --force to overwrite it")
        writable_dir(out.parent, "--out")
        m = sample_map(spec, args.seed)
        save_scenario(m, out)
        polygons = f" + {m.n_polygons} polygon" if m.n_polygons else ""
        print(f"wrote {out}: {m.name}, {len(m.static_threats)} static + {len(m.moving_threats)} "
              f"moving{polygons} threats")
        return 0
    if args.scenario_command == "import-geojson":
        return _import_geojson(args)
    scenario = load_scenario(args.file)
    if isinstance(scenario, FixedMap):
        ok = map_is_solvable(scenario)
        polygons = f" + {scenario.n_polygons} polygon" if scenario.n_polygons else ""
        print(f"{args.file}: valid fixed map '{scenario.name}', {scenario.n_threats} circle{polygons} threats; "
              f"{'a path exists' if ok else 'NO path from start to target'} at t = 0 "
              f"({GeneratorSpec.grid_cell_m:g} m grid, {GeneratorSpec.path_margin_m:g} m margin)")
        return 0 if ok else 1
    stats = rejection_stats(scenario, 20, seed=0)
    polygons = f" + {scenario.n_polygons} polygon" if scenario.n_polygons else ""
    what = f"{scenario.n_static} static + {scenario.n_moving} moving{polygons} threats"
    if scenario.mix:  # docs/curriculum.md
        what = f"a mixture of {len(scenario.leaves())} generators (up to {scenario.n_threats} circle threats)"
    elif scenario.family != "random":
        what += f" beside the {scenario.family} family's circles (up to {scenario.n_threats} in all)"
    print(f"{args.file}: valid generator '{scenario.name}', {what}; 20 solvable layouts drawn, "
          f"{100 * stats['rejected_share']:.0f} % of draws rejected")
    return 0


def _import_geojson(args: argparse.Namespace) -> int:
    """``scenario import-geojson``: everything is read and validated before the file is written."""
    import math

    from hppo_uav.world.gis import import_geojson
    from hppo_uav.world.scenario import map_is_solvable, save_scenario

    out = Path(args.out)
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise UserError(f"--out {out}: must end in .yaml or .yml")
    if out.exists() and not args.force:
        raise UserError(f"--out {out}: exists; pass --force to overwrite it")
    if not (math.isfinite(args.margin) and args.margin >= 0):
        raise UserError(f"--margin must be a finite number >= 0, got {args.margin!r}")
    arena = None
    if args.arena is not None:
        try:
            arena = tuple(float(v) for v in args.arena.split(","))
        except ValueError:
            arena = ()
        if len(arena) != 2 or not all(math.isfinite(v) and v > 0 for v in arena):
            raise UserError(f"--arena must be LENGTH,WIDTH in metres (two numbers > 0), got {args.arena!r}")
    m = import_geojson(args.file, margin_m=args.margin, arena_m=arena)
    writable_dir(out.parent, "--out")
    save_scenario(m, out)
    print(f"wrote {out}: {m.name}, {m.n_polygons} polygon threats ({m.n_polygon_edges} edges), arena "
          f"{m.arena.length_m:.0f} x {m.arena.width_m:.0f} m; "
          f"{'a path exists' if map_is_solvable(m) else 'NO path from start to target'} at t = 0")
    return 0
