"""python -m hppo_uav: the hppo-uav command."""

from hppo_uav.cli import main

raise SystemExit(main())
