"""``hppo-uav render``: one flight of a scripted controller drawn like the paper's Fig. 13 (and Fig. 14)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hppo_uav.cli.common import (
    scripted_controller,
    writable_dir,
)
from hppo_uav.errors import UserError


def run(args: argparse.Namespace) -> int:
    from hppo_uav.envs.single import ManeuverEnv
    from hppo_uav.rollout import fly
    from hppo_uav.viz.render import save_gif, save_png

    png_path = Path(args.out)
    if png_path.suffix.lower() != ".png":
        raise UserError(f"--out {png_path}: must end in .png")
    gif_path = None
    if args.gif is not None:
        gif_path = png_path.with_suffix(".gif") if args.gif is True else Path(args.gif)
        if gif_path.suffix.lower() != ".gif":
            raise UserError(f"--gif {gif_path}: must end in .gif")
    if args.fps < 1:
        raise UserError(f"--fps must be >= 1, got {args.fps}")
    env = ManeuverEnv(args.scenario)
    flight = fly(env, scripted_controller(args.controller, env.config), seed=args.seed)
    for path in (png_path, gif_path):
        if path is not None:
            writable_dir(path.parent, "--out" if path is png_path else "--gif")
    written = [save_png(flight, png_path)]
    if gif_path is not None:
        written.append(save_gif(flight, gif_path, fps=args.fps))
    print(f"{flight.name} seed {args.seed}: {flight.event} after {flight.flight_time_s:.0f} s, "
          f"{flight.path_length_m:.0f} m flown; wrote {', '.join(map(str, written))}")
    return 0
