"""``identify``: calibrate the model from recorded runs."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from butterfly_robot.cli._output import print_json


def _cmd_identify(args: argparse.Namespace) -> int:
    from butterfly_robot.config import load_config, save_config
    from butterfly_robot.identification import PARAMETERS, IdentifySettings, identify
    from butterfly_robot.io import check_new_file, prepare_output_dir, write_folder
    from butterfly_robot.logs import describe_log, read_log
    from butterfly_robot.loop import loop_options

    cfg = load_config(args.config)
    if args.export:
        check_new_file(args.export, "--export")
    if args.out:
        prepare_output_dir(Path(args.out), force=args.force)
    free = None
    if args.free:
        free = [n.strip() for n in args.free.split(",") if n.strip()]
        unknown = [n for n in free if n not in PARAMETERS]
        if unknown:
            raise ValueError(f"--free: unknown {unknown}; choose from {', '.join(PARAMETERS)}")
    rows = [r.strip() for r in args.rows.split(",") if r.strip()]
    opts = loop_options(cfg.loop, realistic=True)
    q = 2 * math.pi / opts.observer_settings().encoder_counts
    runs = [read_log(p, encoder_rad_per_count=q) for p in args.log]
    quiet = args.json and not args.progress
    res = identify(
        runs,
        cfg,
        free=free,
        rows=rows,
        settings=IdentifySettings(
            bootstrap=args.bootstrap, allow_negative_viscous=args.allow_negative_viscous
        ),
        progress=None if quiet else (lambda m: print(f"identify: {m}", file=sys.stderr)),
    )
    geo = _fit_geometry(args, cfg, runs, res)
    if args.out:

        def write(folder: Path) -> None:
            from butterfly_robot.io import atomic_write, atomic_write_json

            atomic_write_json(folder / "identify.json", _with_geometry(res.summary(), geo))
            fig = res.figure()
            import io

            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=100)
            atomic_write(folder / "identify.png", lambda fh: fh.write(buf.getvalue()))

        write_folder(Path(args.out), write, force=args.force)
    summary = _with_geometry(res.summary(), geo)
    if args.json:
        print_json(summary)
        if args.export:
            save_config(_exported(res.config(cfg), geo), args.export)
        return 0
    print(
        f"{'parameter':<18} {'config':>12} {'estimate':>12} {'std. error':>11}  "
        f"{'identified':<10} unit"
    )
    for name, e in res.estimates.items():
        if not e.free:
            continue
        est = f"{e.estimate:>12.5g}" if e.estimate is not None else f"{'n/a':>12}"
        se = f"{e.stderr:.2g}" if e.stderr is not None else ""
        ok = "yes" if e.identified else "no"
        print(f"{name:<18} {e.config_value:>12.5g} {est} {se:>11}  {ok:<10} {e.unit}")
    for name, e in res.estimates.items():
        if e.free and not e.identified:
            print(f"  {name}: not identified, kept at the config: {e.reason}")
    if res.ratio is not None:
        rt = res.ratio
        se = f" +- {rt.stderr:.2g}" if rt.stderr is not None else ""
        ok = "" if rt.identified else f" (not identified: {rt.reason})"
        print(f"J_b / (m r^2) = {rt.estimate:.4g}{se} (what the ball row sees){ok}")
        print(f"scale of (m, J_b): {res.scale}")
    before, after = res.residual_rms["before"], res.residual_rms["after"]
    cb, ca = res.correlation["before"], res.correlation["after"]
    rows_text = []
    if res.used["frame_row"]:
        rows_text.append(
            f"frame row: residual rms {before[0]:.3g} -> {after[0]:.3g} N m s, correlation "
            f"{cb[0]:.4f} -> {ca[0]:.4f}"
        )
    if res.used["ball_row"]:
        rows_text.append(
            f"ball row (per unit mass): residual rms {before[1]:.3g} -> {after[1]:.3g}, "
            f"correlation {cb[1]:.4f} -> {ca[1]:.4f}"
        )
    print("; ".join(rows_text) + " (config -> identified)")
    print(
        f"intervals used: {res.used['frame_row']} frame rows, {res.used['ball_row']} ball rows; "
        f"dropped: {res.dropped}"
    )
    for log in res.logs:
        wf, wb = log["weight_frame_row"], log["weight_ball_row"]
        print(
            f"  {log['source']} ({log['kind']}): frame rows {log['frame_rows_used']} "
            f"(share {log['share_frame_row']:.0%}), ball rows {log['ball_rows_used']} "
            f"(share {log['share_ball_row']:.0%}), outliers {log['outliers']}, weights "
            f"{'-' if wf is None else f'{wf:.3g}'} / {'-' if wb is None else f'{wb:.3g}'}"
        )
    for log in res.logs:
        for line in describe_log(log):  # runs left out, lines skipped, times re-timed
            print(line)
    if geo is not None:
        _print_geometry(geo)
    if args.out:
        print(f"wrote {args.out}/identify.json, identify.png")
    if args.export:
        # After the table: a config the estimates cannot make is refused, with the numbers shown.
        save_config(_exported(res.config(cfg), geo), args.export)
        kept = [n for n, e in res.estimates.items() if e.free and not e.identified]
        print(
            f"wrote {args.export}"
            + (f" (kept at the config, not identified: {', '.join(kept)})" if kept else "")
        )
    return 0


# -- the rolling geometry and the camera's pose (docs/identification.md, "Geometry") ------
def _fit_geometry(args: argparse.Namespace, cfg: Any, runs: list[Any], res: Any) -> Any:
    """The geometry fit of ``--geometry`` (None when off, or by default on logs
    without the ball)."""
    from butterfly_robot.identification.geometry import (
        MIN_FRAMES,
        GeometrySettings,
        camera_positions,
        fit_geometry,
    )

    choice = args.geometry
    if choice == "none":
        return None
    latency = None
    est = res.estimates.get("camera_latency")
    # The identified latency, when identify found it (the rotation absorbs a latency error).
    if est is not None and est.free and est.identified and est.value is not None:
        latency = float(est.value)
    settings = GeometrySettings(
        target=choice or "radius", latency=latency, bootstrap=args.bootstrap
    )
    if choice is None:
        lat = latency if latency is not None else float(cfg.loop.get("camera_latency_s", 0.0))
        if sum(len(camera_positions(r, lat)[0]) for r in runs) < MIN_FRAMES:
            return None
    return fit_geometry(runs, cfg, settings)


def _with_geometry(summary: dict[str, Any], geo: Any) -> dict[str, Any]:
    return {**summary, "geometry": geo.summary()} if geo is not None else summary


def _exported(config: Any, geo: Any) -> Any:
    """The exported config with the fitted geometry, when it is identified."""
    return geo.config(config) if geo is not None else config


def _print_geometry(geo: Any) -> None:
    for line in geo.describe():
        print(line)
    if not geo.identified:
        print("  --export keeps the config's ball radius and half gap (not identified)")


def register(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """Add ``identify``."""
    p = sub.add_parser(
        "identify",
        help="calibrate the model (inertias, axle friction, camera latency) from recorded runs",
        description="Fit the frame inertia, the ball's mass and inertia, the axle friction "
        "and the camera latency to recorded runs (docs/identification.md).",
    )
    common(p)
    p.add_argument(
        "--log",
        action="append",
        required=True,
        metavar="FILE",
        help="a recorded run (CSV or key=value lines); repeat for several",
    )
    p.add_argument(
        "--free",
        default=None,
        metavar="NAMES",
        help="comma-separated parameters to fit (default: all): frame_inertia, "
        "ball_mass, ball_inertia, coulomb_forward, coulomb_backward, viscous, "
        "camera_latency; the others stay at the config",
    )
    p.add_argument(
        "--rows",
        default="frame,ball",
        metavar="ROWS",
        help="rows of the equations to fit: frame, ball or both (default)",
    )
    p.add_argument(
        "--bootstrap",
        type=int,
        default=200,
        metavar="N",
        help="bootstrap resamples for the standard errors (default 200)",
    )
    p.add_argument(
        "--geometry",
        choices=("none", "radius", "gap"),
        default=None,
        help="fit the rolling radius as the ball radius at the config's half gap (radius) "
        "or as the half gap at its ball radius (gap), with the camera's scale and "
        "rotation, from the ball's positions; none: skip (default: radius when the logs "
        "have the ball)",
    )
    p.add_argument(
        "--export",
        default=None,
        metavar="FILE",
        help="write the config with the identified values, the geometry included (a new file)",
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="write identify.json and identify.png there (a new folder)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace DIR if this package wrote it (never other files)",
    )
    p.add_argument(
        "--allow-negative-viscous",
        action="store_true",
        help="accept a negative viscous friction as identified (not physical for an axle; "
        "by default it is reported but not identified)",
    )
    p.add_argument("--progress", action="store_true", help="progress on stderr with --json")
    p.set_defaults(func=_cmd_identify)
