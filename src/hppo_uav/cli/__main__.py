"""``python -m hppo_uav.cli``, the same as ``hppo-uav``."""

from hppo_uav.cli import main

raise SystemExit(main())
