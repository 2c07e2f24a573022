"""Return against success, per evaluation: ``python scripts/return_vs_success.py EVAL.json ...``
where each file is the output of ``hppo-uav evaluate ... --json`` (its per-episode events and
returns). Prints success, the mean return, the mean return of the arrived and of the failed
episodes, and the correlation of the return with success (docs/sensing.md)."""

import json
import sys

import numpy as np

for path in sys.argv[1:]:
    d = json.load(open(path))
    ev = np.array(d["per_episode"]["event"])
    ret = np.array(d["per_episode"]["return"])
    win = ev == "arrival"
    r = np.corrcoef(ret, win.astype(float))[0, 1]
    print(f"{path.split('/')[-1]}: success {100 * win.mean():.1f} %, return {ret.mean():.1f}, "
          f"arrived {ret[win].mean():.1f}, failed {ret[~win].mean():.1f}, corr(return, success) {r:.2f}")
