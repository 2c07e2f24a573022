"""Return against success: ``python scripts/return_vs_success.py FILE ...``.

An ``EVAL.json`` (the output of ``hppo-uav evaluate ... --json``, with its per-episode events and
returns): success, the mean return, the mean return of the arrived and of the failed episodes, and
the correlation of the return with success (docs/sensing.md).

A run's ``metrics.csv`` (one row per training iteration): the training episodes' mean return,
success rate and length in each window of ``--window`` env steps (default 1M), to see whether the
return a learner is paid keeps tracking success over a long run (docs/performance.md)."""

import argparse
import csv
import json

import numpy as np


def from_eval(path: str) -> None:
    d = json.load(open(path))
    ev = np.array(d["per_episode"]["event"])
    ret = np.array(d["per_episode"]["return"])
    win = ev == "arrival"
    r = np.corrcoef(ret, win.astype(float))[0, 1]
    print(f"{path.split('/')[-1]}: success {100 * win.mean():.1f} %, return {ret.mean():.1f}, "
          f"arrived {ret[win].mean():.1f}, failed {ret[~win].mean():.1f}, corr(return, success) {r:.2f}")


def from_metrics(path: str, window: int) -> None:
    rows = [r for r in csv.DictReader(open(path)) if r.get("charts/episodic_return")]
    step = np.array([int(r["global_step"]) for r in rows])
    cols = {k: np.array([float(r[k]) for r in rows])
            for k in ("charts/episodic_return", "charts/success_rate", "charts/episodic_length")}
    print(f"{path}: training episodes per {window:,} env steps (the mean over the window's iterations)")
    print("| env steps | return | success | episode steps |")
    print("|---|---|---|---|")
    for lo in range(0, int(step.max()), window):
        sel = (step > lo) & (step <= lo + window)
        if sel.any():
            hi = min(lo + window, int(step.max()))
            print(f"| {lo:,}-{hi:,} | {cols['charts/episodic_return'][sel].mean():.1f} | "
                  f"{cols['charts/success_rate'][sel].mean():.3f} | {cols['charts/episodic_length'][sel].mean():.0f} |")


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("files", nargs="+", metavar="FILE", help="EVAL.json or metrics.csv")
    p.add_argument("--window", type=int, default=1_000_000, help="env steps per row of a metrics.csv")
    args = p.parse_args()
    for f in args.files:
        if f.endswith(".csv"):
            from_metrics(f, args.window)
        else:
            from_eval(f)
