"""``python -m butterfly_robot.logs FILE...``: what the reader makes of each log.

One line per file (samples, median period, time span, camera frames, re-timed
samples, skipped and malformed lines, recordings), or ``--json`` for the summaries.
Exit 0 if every file reads, 2 if one is refused (its reason on stderr).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from butterfly_robot.logs import LogError, read_log

    p = argparse.ArgumentParser(prog="python -m butterfly_robot.logs", description=__doc__)
    p.add_argument("files", nargs="+", metavar="FILE", help="logs (CSV or key=value, .xz ok)")
    p.add_argument("--json", action="store_true", help="the full summaries as JSON")
    args = p.parse_args(argv)
    out = []
    code = 0
    for f in args.files:
        try:
            run = read_log(f)
        except LogError as exc:
            print(f"error: {exc}", file=sys.stderr)
            code = 2
            continue
        s = run.summary()
        dt = np.diff(run.t)
        period = float(np.median(dt))
        s["median_period_s"] = period
        s["theta_range_rad"] = [float(np.min(run.theta)), float(np.max(run.theta))]
        out.append(s)
        if not args.json:
            kinds = ", ".join(f"{k} {v}" for k, v in run.skipped_by_kind.items() if v)
            print(
                f"{f}: {len(run.t)} samples, median period {period * 1e3:.3f} ms, "
                f"t {run.t[0]:.6g} to {run.t[-1]:.6g} s, {run.frames} camera frames, "
                f"{run.retimed} re-timed (at most {run.max_time_shift * 1e3:.3g} ms), "
                f"skipped {run.skipped} ({kinds or 'none'}), malformed {run.malformed}"
                + (f", run {run.run_index} of {len(run.runs)}" if run.runs else "")
            )
    if args.json:
        import json

        from butterfly_robot.io import to_jsonable

        # Strict JSON, as the CLI prints it (NaN as null).
        print(json.dumps(to_jsonable({"logs": out}), indent=2, allow_nan=False))
    return code


if __name__ == "__main__":
    raise SystemExit(main())
