"""Mutation testing of one core module with mutmut, at low priority.

Usage (from the repository root, with the test extra and the mutation extra installed)::

    python tools/mutation.py verdict            # mutate, run, print the summary
    python tools/mutation.py verdict --count    # only generate the mutants and count them
    python tools/mutation.py verdict --summary  # print the summary of the last run
    python tools/mutation.py --list             # the modules and their test selections

Each module has its own mutants folder, ``mutants/MODULE`` (git-ignored), its own
files to mutate and its own FAST test selection: the unit tests of that room, without
the slow studies and without the command-line tests. mutmut runs, for each mutant,
only the tests of that selection that reached the mutated function in a first clean
run, so a mutant costs about the time of the tests that can see it.

The configuration common to every module is ``[tool.mutmut]`` in ``pyproject.toml``;
this script only sets what differs between modules (``only_mutate``, the test
selection and ``mutants_dir``) and runs at ``nice`` 10 on one worker unless
``--workers`` says more, because the machines this runs on are shared
(docs/testing.md). ``--summary`` lists the mutants that were not killed and
``--survivors FILE`` writes each of them as a diff;
``python tools/mutation.py MODULE --show NAME`` shows one. A run that is interrupted goes on
where it stopped when started again.

Before any test, mypy checks the mutants as ``.ci/run`` checks the source
(:data:`TYPE_CHECK`): a mutant it rejects would fail CI, so it counts as caught and its
tests are not run (``--no-type-check`` runs them anyway). ``--type-check FILE`` runs
that pass alone and lists what it catches, for a module run without it.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# The verdict tests of tests/test_mirror.py (the others there plan, design and export).
_MIRROR_VERDICT = [
    "tests/test_mirror.py::" + name
    for name in (
        "test_a_standing_error_below_the_orbit_is_not_held",
        "test_a_y_dot_error_of_either_sign_is_not_held",
        "test_a_ball_too_slow_or_too_fast_is_not_held",
        "test_the_judged_errors_are_the_largest_absolute_values",
        "test_an_error_exactly_at_its_tolerance_is_held",
        "test_an_i_error_exactly_at_its_tolerance_is_held",
        "test_saturation_exactly_at_its_fraction_is_not_saturated",
        "test_the_clockwise_orbit_is_held_like_its_mirror_image",
        "test_a_clockwise_ball_that_turns_counter_clockwise_rolled_back",
    )
]

# The command-line `simulate` tests (they run whole closed loops, seconds each).
_NOT_CLI = ["-k", "not test_backward_rolling_run and not test_the_readme_stabilized_run"]

# module name -> (files to mutate, relative to the repository root; test selection, as
# pytest arguments)
MODULES: dict[str, tuple[list[str], list[str]]] = {
    "verdict": (
        ["src/butterfly_robot/simulation/verdict.py"],
        [
            "tests/test_verdict.py",
            "tests/test_hold_factor.py",
            "tests/test_per_tick.py::test_a_peak_between_two_samples_is_judged_on_the_tick",
            *_MIRROR_VERDICT,
            *_NOT_CLI,
        ],
    ),
    "logs": (
        ["src/butterfly_robot/logs/*.py"],
        ["tests/test_logs.py", "tests/test_robot_logs.py"],
    ),
    "fit": (
        ["src/butterfly_robot/identification/fit.py"],
        ["tests/test_identification.py", "tests/test_claims.py"],
    ),
    "identification": (
        ["src/butterfly_robot/identification/*.py"],
        ["tests/test_identification.py", "tests/test_geometry_fit.py", "tests/test_claims.py"],
    ),
    "transverse": (
        ["src/butterfly_robot/control/transverse.py"],
        ["tests/test_stabilization.py", "tests/test_sampled.py"],
    ),
    "control": (
        ["src/butterfly_robot/control/*.py"],
        [
            "tests/test_stabilization.py",
            "tests/test_sampled.py",
            "tests/test_radius.py",
            "tests/test_friction_window.py",
            "tests/test_return_map.py",
            "tests/test_observer.py",
            "tests/test_integrators.py",
            "tests/test_controller.py",
            "tests/test_riccati.py",
        ],
    ),
    "reduced": (
        ["src/butterfly_robot/planning/reduced.py"],
        ["tests/test_planning.py"],
    ),
    "model": (
        ["src/butterfly_robot/model/*.py"],
        [
            "tests/test_dynamics.py",
            "tests/test_geometry.py",
            "tests/test_bounds.py",
            "tests/test_contact_forces.py",
            "tests/test_reference_model.py",
            "tests/test_shapes.py",
            "tests/test_parameters.py",
        ],
    ),
}

# Never with the mutants: the slow studies and the command line (it starts processes
# that import the package from the installed copy, not from the mutants).
DESELECT = ["-m", "not slow", "-p", "no:randomly", "-p", "no:cacheprovider"]


# mypy as `.ci/run` runs it, over the mutants folder: a mutant that makes it fail would
# fail CI, so mutmut counts it "caught by type check" and runs no test for it. The two
# options only answer mutmut's scaffolding (each mutant is a function of the same name,
# under `type: ignore` headers), not anything a mutant changes. mutmut recognises mypy
# by the command's first word being exactly "mypy", so it is looked up on PATH.
TYPE_CHECK = [
    "mypy",
    "src",
    "--output",
    "json",
    "--no-warn-unused-ignores",
    "--disable-error-code",
    "no-redef",
]


def _configure(module: str, *, type_check: bool = True) -> None:
    from mutmut import configuration

    files, tests = MODULES[module]
    base = configuration._load_config()
    mutants_dir = Path("mutants") / module
    configuration._config = dataclasses.replace(
        base,
        only_mutate=files,
        pytest_add_cli_args_test_selection=[*tests, *DESELECT],
        mutants_dir=mutants_dir,
        resolved_mutated_source_paths=[
            (Path.cwd() / mutants_dir / p).resolve() for p in base.source_paths
        ],
        log_file_path=str(mutants_dir / "mutmut-debug.log"),
        type_check_command=TYPE_CHECK if type_check else [],
    )
    # The interpreter's own mypy (the test extra's), whatever PATH the shell has.
    bin_dir = str(Path(sys.executable).parent)
    os.environ["PATH"] = bin_dir + os.pathsep + os.environ.get("PATH", "")


def _summary(module: str) -> int:
    from mutmut.mutation.data import SourceFileMutationData
    from mutmut.stats import status_by_exit_code
    from mutmut.utils.file_utils import walk_mutatable_files

    kinds = ("killed", "timeout", "typed", "survived", "no tests", "not checked")
    total: Counter[str] = Counter()
    left: list[str] = []
    print(f"{'file':48s} {'mutants':>7s} " + " ".join(f"{k:>11s}" for k in kinds))
    for path in walk_mutatable_files():
        data = SourceFileMutationData(path=path)
        data.load()
        counts = Counter(_short(status_by_exit_code[v]) for v in data.exit_code_by_key.values())
        n = sum(counts.values())
        print(f"{path!s:48s} {n:7d} " + " ".join(f"{counts[k]:11d}" for k in kinds))
        total.update(counts)
        left += [
            f"{k}: {status_by_exit_code[v]}"
            for k, v in data.exit_code_by_key.items()
            if status_by_exit_code[v] in ("survived", "no tests", "suspicious", "segfault")
        ]
    n = sum(total.values())
    done = n - total["not checked"]
    caught = total["killed"] + total["timeout"] + total["typed"]
    rate = caught / done if done else float("nan")
    print(
        f"{module}: {n} mutants, {done} checked, {caught} killed, timed out or caught by"
        f" mypy ({rate:.1%})"
    )
    print(f"counts: {dict(total)}")
    for line in left:
        print("    " + line)
    return 0


def _short(status: str) -> str:
    return "typed" if status == "caught by type check" else status


def _type_check(module: str, out: Path) -> int:
    """mypy's pass alone over a module whose mutants exist (``--count`` or a run): write
    ``{mutant: mypy's error}`` for every mutant it catches to ``out`` (a new file,
    written whole or not at all), for modules run before the pass was part of every
    run."""
    from mutmut.mutation.file_mutation import filter_mutants_with_type_checker

    from butterfly_robot.io import atomic_write_json

    caught = filter_mutants_with_type_checker()
    atomic_write_json(out, {k: v.error.error_description for k, v in sorted(caught.items())})
    print(f"{len(caught)} mutants caught by mypy, written to {out}")
    return 0


def _new_file(parser: argparse.ArgumentParser, path: Path | None, flag: str) -> Path | None:
    """``path`` resolved, if the package's rule allows writing it (a new file only);
    checked before any work. The package is imported only here, for the two listing
    options: a run must import it from the mutants folder, never from ``src``."""
    if path is None:
        return None
    from butterfly_robot.errors import OutputPathError
    from butterfly_robot.io import check_new_file

    try:
        return check_new_file(path, flag).resolve()
    except OutputPathError as exc:
        parser.error(str(exc))


def _survivors(module: str, out: Path) -> int:
    """Write the diff of every mutant that was not killed to ``out`` (a new file,
    written whole or not at all)."""
    from mutmut.mutation.data import SourceFileMutationData
    from mutmut.mutation.diff_apply import get_diff_for_mutant
    from mutmut.stats import status_by_exit_code
    from mutmut.utils.file_utils import walk_mutatable_files

    from butterfly_robot.io import atomic_write_text

    parts: list[str] = []
    for path in walk_mutatable_files():
        data = SourceFileMutationData(path=path)
        data.load()
        for key, code in data.exit_code_by_key.items():
            status = status_by_exit_code[code]
            if status in ("killed", "timeout", "not checked", "caught by type check"):
                continue
            parts.append(f"## {key}: {status}\n\n{get_diff_for_mutant(key, path=path)}\n")
    atomic_write_text(out, "\n".join(parts))
    print(f"{len(parts)} mutants written to {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("module", nargs="?", choices=sorted(MODULES))
    parser.add_argument("--count", action="store_true", help="only generate and count")
    parser.add_argument("--summary", action="store_true", help="summary of the last run")
    parser.add_argument("--show", metavar="NAME", help="the diff of one mutant")
    parser.add_argument(
        "--survivors", metavar="FILE", type=Path, help="write every survivor's diff to FILE"
    )
    parser.add_argument("--list", action="store_true", help="the modules and their tests")
    parser.add_argument(
        "--type-check",
        metavar="FILE",
        type=Path,
        help="only mypy's pass: write the mutants it catches to FILE (JSON)",
    )
    parser.add_argument(
        "--no-type-check", action="store_true", help="run every mutant's tests, mypy or not"
    )
    parser.add_argument(
        "--workers", type=int, default=1, help="mutants run side by side (default 1)"
    )
    parser.add_argument(
        "mutants", nargs="*", default=[], help="mutant names or globs (default: all)"
    )
    # Options may come between the module and the mutant names.
    args = parser.parse_intermixed_args(argv)
    if args.list or args.module is None:
        for name, (files, tests) in MODULES.items():
            print(f"{name:15s} {' '.join(files)}\n{'':15s} tests: {' '.join(tests)}")
        return 0 if args.list else 2

    if args.workers < 1:
        parser.error(f"--workers must be at least 1, got {args.workers}")
    survivors = _new_file(parser, args.survivors, "--survivors")
    typed = _new_file(parser, args.type_check, "--type-check")
    os.chdir(ROOT)
    # The mutants must be imported from mutants/MODULE/src, never from a PYTHONPATH.
    os.environ.pop("PYTHONPATH", None)
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != ROOT / "src"]
    try:
        os.nice(10)
    except OSError:
        pass
    _configure(args.module, type_check=not args.no_type_check)

    if args.summary:
        return _summary(args.module)
    if survivors is not None:
        return _survivors(args.module, survivors)
    if typed is not None:
        return _type_check(args.module, typed)
    if args.show:
        from mutmut.__main__ import cli

        return cli(["show", args.show], standalone_mode=False) or 0
    if args.count:
        from mutmut.__main__ import copy_also_copy_files, copy_src_dir, create_mutants
        from mutmut.configuration import get_mutants_dir

        get_mutants_dir().mkdir(parents=True, exist_ok=True)
        copy_src_dir()
        copy_also_copy_files()
        create_mutants(1)
        return _summary(args.module)

    from mutmut.__main__ import _run

    _run(args.mutants, max_children=args.workers)
    return _summary(args.module)


if __name__ == "__main__":
    sys.exit(main())
