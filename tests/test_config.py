"""Configuration files: defaults, round trip, and every rejection with its message."""

from __future__ import annotations

import numpy as np
import pytest

from butterfly_robot import (
    Circle,
    ConfigError,
    FrameGeometryError,
    Robot,
    RobotConfig,
    load_config,
    save_config,
)


def write(tmp_path, text):
    p = tmp_path / "robot.toml"
    p.write_text(text)
    return p


def test_defaults_are_thesis_table_4_1():
    cfg = load_config(None)
    p = cfg.params
    assert (p.ball.mass, p.ball.radius, p.ball.half_gap, p.ball.inertia) == (
        3.0e-3,
        16.55e-3,
        12.5e-3,
        5.48e-7,
    )
    assert p.frame_inertia == 1.581e-3 and p.gravity == 9.81
    assert (p.shape.a, p.shape.b) == (0.1095, 0.0405)
    assert cfg.vhc.c == 0.49
    assert (cfg.launch.varphi, cfg.launch.varphi_dot) == (0.0, 4.3)


def test_round_trip(tmp_path):
    cfg = load_config(write(tmp_path, '[frame]\nshape = "circle"\nradius = 0.09\n[vhc]\nc = 0.3\n'))
    assert isinstance(cfg.params.shape, Circle)
    out = tmp_path / "again.toml"
    save_config(cfg, out)
    again = load_config(out)
    assert again.to_dict() == cfg.to_dict()


def test_robot_from_config_reads_the_robot_of_the_file(tmp_path):
    """`Robot.from_config` (model) reads the file without the config room: the same
    robot as `load_config`, thin-shell inertia included, and the same refusal of a key
    no table holds; `None` is the thesis robot."""
    text = '[ball]\nmass = 0.006\n[frame]\nshape = "ellipse"\nsemi_axis_x = 0.1\n'
    text += "semi_axis_y = 0.08\n[vhc]\nc = 0.3\n"
    p = write(tmp_path, text)
    assert Robot.from_config(p).params == load_config(p).params
    assert Robot.from_config(None).params == Robot().params
    bad = write(tmp_path, "[ball]\ncolour = 1\n")
    with pytest.raises(ConfigError, match=r"unknown key `ball\.colour`"):
        Robot.from_config(bad)


def test_the_loop_table_of_the_file_is_the_loop_description():
    """The `[loop]` keys the file accepts (config_file, below the model) are exactly the
    ones the loop's description reads (loop, above control): the two floors agree."""
    from butterfly_robot import loop
    from butterfly_robot.config_file import TABLES

    assert set(TABLES["loop"]) == set(loop.LOOP_KEYS) | set(loop._MISMATCH_KEYS)
    assert set(loop.TUNING_KEYS) <= set(loop.LOOP_KEYS)


def test_thin_shell_inertia_when_not_given(tmp_path):
    cfg = load_config(write(tmp_path, "[ball]\nmass = 0.006\n"))
    assert cfg.params.ball.inertia == pytest.approx(2 / 3 * 0.006 * 16.55e-3**2)
    assert cfg.params.ball.inertia_from_shell
    assert any("thin shell" in n for n in cfg.notes)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "[ball]\nmass = -1.0\n",
            r"`ball.mass` must be a finite number >= 1e-06 and <= 10 \(kg\), got -1.0",
        ),
        ("[ball]\nmass = nan\n", r"`ball.mass` must be a finite number"),
        ('[ball]\nmass = "heavy"\n', r"`ball.mass` must be a finite number .* of type str"),
        ("[ball]\nmass = true\n", r"`ball.mass` must be a finite number .* of type bool"),
        ("[ball]\nradius = 0.01\n", r"`ball.radius` = 0.01 m must be larger than `ball.half_gap`"),
        # 1800 times the thin shell, the largest inertia a ball of that mass and size has.
        ("[ball]\ninertia = 1e-3\n", r"`ball.inertia` = 0.001 kg m\^2 is 1.83e\+03 times 2/3 m"),
        ("[ball]\ncolour = 1\n", r"unknown key `ball.colour`"),
        ("[motor]\nlimit = 1\n", r"unknown table `\[motor\]`"),
        ("mass = 1\n", r"`mass` is not in a table: .* write it under \[ball\]"),
        ("ball = 1\n", r"`ball` must be a table \(\[ball\]\), got 1"),
        ("[frame]\nb = 0.2\n", r"`frame.b` = 0.2 must be smaller than `frame.a` = 0.1095"),
        (
            "[frame]\nb = false\n",
            r"`frame.b` must be a finite number >= 0 and <= 10 \(m\), got False",
        ),
        ('[frame]\nshape = "square"\n', r"`frame.shape` = 'square' is not known"),
        ('[frame]\nshape = "circle"\na = 0.1\n', r"`frame.a` is not a key of shape 'circle'"),
        ("[frame]\ninertia = 0\n", r"`frame.inertia` must be a finite number >= 1e-09"),
        ("[environment]\ngravity = inf\n", r"`environment.gravity` must be a finite number"),
        ('[vhc]\nfamily = "poly"\n', r"`vhc.family` = 'poly' is not known"),
        ("[launch]\nvarphi_dot = true\n", r"`launch.varphi_dot` must be a finite number"),
        ("[launch]\nvarphi_dot = 0.0\n", r"`launch.varphi_dot` must not be 0"),
        ("[launch]\nvarphi = 1e20\n", r"`launch.varphi` must be a finite number >= -6.28319"),
        ("[control]\nr = 1e-8\n", r"`control.r` must be a finite number >= 1e-06"),
        ("[control]\nq = [1e8, 1, 1]\n", r"`control.q\[0\]` must be a finite number >= 0 and"),
        ("[control]\nq = [true, 1, 1]\n", r"`control.q\[0\]` must be a finite number"),
        ("[control]\nq = [0, 1, 1]\n", r"`control.q\[0\]` .* must be > 0"),
        ("[loop]\nseed = 1.5\n", r"`loop.seed` must be a whole number >= 0, got 1.5"),
        ("[loop]\nencoder_counts = 4.5\n", r"`loop.encoder_counts` must be a whole number"),
        ("[loop]\ncamera_rate_hz = true\n", r"`loop.camera_rate_hz` must be a finite number"),
        ("[ball\n", r"is not valid TOML"),
    ],
)
def test_rejections_name_key_value_and_rule(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message):
        load_config(write(tmp_path, text))


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read configuration file"):
        load_config(tmp_path / "nope.toml")


def test_frame_that_cannot_carry_the_ball(tmp_path):
    cfg = load_config(write(tmp_path, "[frame]\nb = 0.07\n"))
    with pytest.raises(FrameGeometryError, match="cusp"):
        Robot(cfg.params)


def test_invalid_utf8_names_the_file_and_line(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes(b"[ball]\n# masse \xe9\nmass = 0.003\n")
    with pytest.raises(ConfigError, match=r"latin1.toml' is not UTF-8 text \(byte 15, line 2\)"):
        load_config(p)


def test_numpy_scalars_are_numbers():
    """A value computed with NumPy is accepted as the float it stands for."""
    cfg = RobotConfig.from_dict(
        {"ball": {"mass": np.float32(0.003)}, "vhc": {"c": np.float64(0.3)}}
    )
    assert cfg.params.ball.mass == pytest.approx(0.003, rel=1e-7)
    assert type(cfg.params.ball.mass) is float


def test_config_error_is_value_error_and_names_no_internal_field():
    assert issubclass(ConfigError, ValueError)
    with pytest.raises(ValueError, match=r"`loop.camera_rate_hz`, --camera-rate"):
        from butterfly_robot.loop import loop_options

        loop_options({"camera_rate_hz": -5.0})
