"""The ``bench`` command: speed next to the hand-written reference model."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from butterfly_robot.cli._output import print_json

#: Most steps of ``--exported-steps``: the timing program keeps each step's time (8
#: bytes) to sort them for the 99.9th percentile, 0.8 GB at the bound.
MAX_EXPORTED_STEPS = 10**8
#: Most ``--repeats`` of each measurement (each repeat of the heavy targets is minutes).
MAX_REPEATS = 100


def _cmd_bench(args: argparse.Namespace) -> int:
    import sys

    from butterfly_robot._checks import integer
    from butterfly_robot.perf import run_bench
    from butterfly_robot.studies.robustness import MAX_RUNS

    # Checked before the first measurement, not minutes later where each is used.
    integer("batch", args.batch, lo=1, hi=MAX_RUNS, error=ValueError, label="`--batch`")
    integer("repeats", args.repeats, lo=1, hi=MAX_REPEATS, error=ValueError, label="`--repeats`")
    integer(
        "exported_steps",
        args.exported_steps,
        lo=0,
        hi=MAX_EXPORTED_STEPS,
        error=ValueError,
        label="`--exported-steps`",
    )
    res = run_bench(
        batch=args.batch,
        repeats=args.repeats,
        progress=lambda s: print(f"bench: {s}", file=sys.stderr, flush=True),
        reference_stabilized=not args.skip_reference_stabilized,
        exported_steps=args.exported_steps,
        targets=not args.skip_targets,
        heavy_targets=args.with_reproduce,
    )
    if args.json:
        print_json(res)
        return 0
    m = res["machine"]
    print(f"machine: {m['cpu_count']} cores, {m['processor']}, Python {m['python']}")
    print(f"{'work':<38} {'interpreted':>11} {'native':>9} {'reference':>10} {'ratio':>8}")
    rows = [
        ("RHS with feed-forward (us/call)", res["rhs_us"], "{:.3g}"),
        ("5 s open loop, rtol 1e-9 (ms)", res["open_loop_5s_ms"], "{:.3g}"),
        ("30 s stabilized, ideal (ms)", res["stabilized_30s_ms"], "{:.4g}"),
    ]
    for label, row, fmt in rows:
        ref = fmt.format(row["reference"]) if "reference" in row else "n/a"
        ratio = f"{row['ratio_native']:.0f}" if "ratio_native" in row else ""
        print(
            f"{label:<38} {fmt.format(row['package']):>11} "
            f"{fmt.format(row['package_native']):>9} {ref:>10} {ratio:>8}"
        )
    st = res["startup_s"]
    print(
        f"import: {st['import_package']:.2f} s (package), {st['import_simulation']:.2f} s "
        f"(simulation API); new process, warm cache: model and first 5 s run "
        f"{st['first_5s_run_with_model_build']:.2f} s"
    )
    b = res["batch"]
    print(
        f"batch of {b['runs']} stabilized 20 s runs ({b['loop']}, {b['workers']} workers): "
        f"{b['wall_s']:.1f} s, {b['runs_per_second']:.0f} runs/s, success {b['success_rate']:.0%}"
    )
    ex = res.get("exported_step")
    if ex and "median_us" in ex:
        print(
            f"exported C controller step ({ex['steps']} steps): median {ex['median_us']:.2f} us, "
            f"99.9th percentile {ex['p999_us']:.2f} us; code and tables "
            f"{ex.get('text_bytes', 'n/a')} B, context {ex['context_bytes']} B"
        )
    print("interpreted: CasADi VM + SciPy; native: compiled C; ratio: reference / native")
    agree = res["open_loop_5s_ms"]["first_period_agreement_rad"]
    print(f"package and reference agree to {agree:.2g} rad over the first period")
    if res.get("targets"):
        from butterfly_robot.perf.targets import Target, targets_table

        print("targets of the second performance issue:")
        found = [Target(**{k: v for k, v in t.items() if k != "met"}) for t in res["targets"]]
        for line in targets_table(found):
            print("  " + line)
    return 0


def register(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    p = sub.add_parser("bench", help="speed of the package next to a plain NumPy/SciPy model")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument(
        "--batch", type=int, default=1000, help="stabilized runs in the batch (default 1000)"
    )
    p.add_argument(
        "--skip-reference-stabilized",
        action="store_true",
        help="skip the reference's 30 s stabilized run (it takes minutes)",
    )
    p.add_argument(
        "--exported-steps",
        type=int,
        default=1_000_000,
        metavar="N",
        help="time N steps of the exported C controller (default 10^6; 0 skips)",
    )
    p.add_argument(
        "--skip-targets",
        action="store_true",
        help="skip the second issue's targets (start-up, plan, realistic loop and study)",
    )
    p.add_argument(
        "--with-reproduce",
        action="store_true",
        help="also time the designs and a full reproduce (minutes)",
    )
    p.add_argument("--repeats", type=int, default=3, help="repeats per measurement (median)")
    p.set_defaults(func=_cmd_bench)
