"""Property-based tests: any input gives the package's named error (exit code 2) or a
result whose physics holds; never a traceback, never a hang (each example time-boxed)."""

from __future__ import annotations

import math

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from butterfly_robot import ButterflyError, ConfigError, Robot, RobotConfig  # noqa: E402
from butterfly_robot.cli.main import main  # noqa: E402
from butterfly_robot.config_file import TABLES as _TABLES  # noqa: E402

# Values a user can type in TOML: numbers of every size and sign, NaN and inf, booleans,
# strings, lists and tables.
scalars = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1.0, max_value=1.0),
    st.floats(min_value=1e-4, max_value=0.2),
    st.integers(min_value=-(10**6), max_value=10**6),
    st.booleans(),
    st.text(max_size=5),
)
values = st.one_of(scalars, st.lists(scalars, max_size=4))


@st.composite
def configs(draw: st.DrawFn) -> dict:
    doc: dict = {}
    for table in draw(st.lists(st.sampled_from([*_TABLES, "motor"]), max_size=4, unique=True)):
        keys = [*_TABLES.get(table, ()), "colour"]
        doc[table] = {
            k: draw(values) for k in draw(st.lists(st.sampled_from(keys), max_size=3, unique=True))
        }
    if draw(st.booleans()):
        doc["mass"] = draw(scalars)
    return doc


TIME_BOX = settings(
    max_examples=40,
    deadline=10000,  # ms per example: a hang or an unbounded request fails the test
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,
)


@TIME_BOX
@given(configs())
def test_any_config_is_refused_by_name_or_gives_a_physical_robot(doc):
    try:
        cfg = RobotConfig.from_dict(doc)
        robot = Robot(cfg.params)
    except ButterflyError as exc:
        assert isinstance(exc, ValueError)
        assert "`" in str(exc)  # the message names the setting
        return
    ball = cfg.params.ball
    assert 0 < robot.geometry.summary().rolling_radius_m < ball.radius
    assert ball.inertia <= 2 / 3 * ball.mass * ball.radius**2 * 1.01
    # The mass matrix of a physical robot is positive definite everywhere.
    for phi in np.linspace(0.0, 2 * math.pi, 7):
        m = robot.dynamics.mass_matrix([0.0, float(robot.geometry.g(phi)), 0.0, 0.0])
        assert np.all(np.linalg.eigvalsh(np.asarray(m, dtype=float)) > 0)
    # A valid config survives its own round trip.
    assert RobotConfig.from_dict(cfg.to_dict()).to_dict() == cfg.to_dict()


numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-5.0, max_value=5.0),
    st.sampled_from([0.0, -1.0, 1e-20, 1e20, 2.0, 0.5]),
).map(repr)
whole = st.one_of(st.integers(min_value=-5, max_value=5000), st.just(100000000)).map(str)


@st.composite
def cli_calls(draw: st.DrawFn) -> list[str]:
    command = draw(st.sampled_from(["simulate", "plan", "analyze-vhc", "design-vhc", "bad"]))
    argv = [command]
    if command == "simulate":
        argv += ["--duration", draw(st.one_of(numbers, st.sampled_from(["0.2", "1e9"])))]
        for flag in draw(
            st.lists(st.sampled_from(["--rtol", "--mu", "--theta-error"]), max_size=2)
        ):
            argv += [flag, draw(numbers)]
        argv += draw(st.sampled_from([[], ["--controller", "none"]]))
    elif command == "plan":
        argv += ["--points", draw(whole)]
    elif command == "analyze-vhc":
        # A scan costs about 0.1 s per point: small counts, or counts it must refuse.
        points = draw(st.one_of(st.integers(-2, 4), st.integers(402, 10**9)).map(str))
        argv += ["--points", points, "--c-range", draw(st.sampled_from(["0:0.6", "1:0", "x"]))]
    elif command == "design-vhc":
        # Only bad budgets or weights: a real design takes a minute (test_design.py).
        argv += draw(
            st.sampled_from(
                [
                    ["--max-evaluations", draw(st.integers(-3, 9).map(str))],
                    ["--weights", draw(numbers), "-1", "1"],
                    ["--mu-max", draw(st.sampled_from(["nan", "-1", "0"]))],
                ]
            )
        )
    return [*argv, "--json"] if command != "bad" else argv


@TIME_BOX
@given(cli_calls())
def test_any_cli_call_ends_in_a_result_or_a_named_error(capsys, argv):
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse: usage errors exit with 2
        rc = exc.code
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    assert rc in (0, 1, 2), (argv, rc, captured.err)
    if rc == 2:
        assert "error" in captured.err
    if rc == 0 and argv[0] == "simulate":
        import json

        data = json.loads(captured.out)
        assert data["status"] == "completed" and math.isfinite(data["t_end_s"])


def test_config_error_names_the_value():
    with pytest.raises(ConfigError, match=r"`ball.mass` must be .* got nan"):
        RobotConfig.from_dict({"ball": {"mass": math.nan}})
