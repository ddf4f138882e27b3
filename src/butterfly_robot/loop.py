"""The description of the robot's control loop: rates, sensors, latency, axle friction,
torque limit, model mismatch and the observer's tuning (the ``[loop]`` table).

The simulator (:mod:`butterfly_robot.simulation.closed_loop`), the exported controller
(:mod:`butterfly_robot.deploy`) and the identification read it; it runs nothing.

Each part is off by default (the ideal loop); :meth:`LoopOptions.realistic` turns them
all on with the hardware values of ``docs/stabilization.md``:

=====================  ==================  ====================================
part                   option              realistic default
=====================  ==================  ====================================
sampled control, ZOH   ``control_rate``    1000 Hz
camera                 ``camera_rate``     120 Hz, ``camera_latency`` 8 ms,
                                           ``camera_noise`` 0.5 mm (std)
frame encoder          ``encoder_counts``  8192 counts per revolution
torque saturation      ``torque_limit``    0.1 N m
axle friction          ``coulomb``         2 mN m, ``viscous`` 0 N m s
model mismatch         ``mismatch``        5 % on ball mass, J_f, ball radius
offset-free observer   ``disturbance_      0.05 N m/sqrt(s)
                       sigma``
=====================  ==================  ====================================

Offset-free control: with ``disturbance_sigma`` the observer also estimates a
disturbance torque ``d`` on the frame (a random walk,
:class:`~butterfly_robot.control.observer.LatencyEKF`) and the loop commands
``u - d_hat``: the standing error that axle friction and a wrong frame inertia or ball
mass leave under proportional feedback goes. It needs the observer
(a camera); with the true state fed back there is nothing to estimate ``d`` from.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from butterfly_robot._checks import integer, real, run_switches
from butterfly_robot.control.observer import MAX_LATENCY_S, EKFSettings
from butterfly_robot.control.sampled import check_control_rate
from butterfly_robot.model.parameters import RobotParameters
from butterfly_robot.model.robot import Robot

__all__ = [
    "CAMERA_NOISE_MIN",
    "DISTURBANCE_SIGMA",
    "LOOP_KEYS",
    "MAX_SAMPLES",
    "MAX_TICKS",
    "MISMATCH_MAX",
    "RADIUS_STD",
    "RADIUS_STD_MAX",
    "SIGMA_ACC",
    "SIGMA_ACC_CALIBRATED",
    "SIGMA_ACC_RADIUS",
    "TUNING_KEYS",
    "LoopOptions",
    "Mismatch",
    "loop_options",
]

#: Largest number of stored samples of one run (``duration / sample_dt``).
MAX_SAMPLES = 1e6
#: Largest number of control ticks of one run (``duration * control_rate``): 10^4 s at
#: the robot's 1 kHz, the longest run MAX_SAMPLES lets store. The compiled loop takes
#: about 15 us a tick (a 20 s run in 0.29 s, ``butterfly-robot simulate --controller
#: stabilizing --realistic --duration 20 --json``, ``wall_time_s``), 2.5 min at the
#: bound; the interpreted loop (``--no-compiled``, 57 s) 200 times more. With
#: ``record_measurements`` each tick keeps 56 bytes (0.56 GB at the bound).
MAX_TICKS = 1e7
#: Default acceleration uncertainty of the observer (rad/s^2): what a model that has not
#: been calibrated needs. The robot of the synthetic logs (frame inertia +20 %, ball
#: inertia -20 %) rolls for 20 s at 0.05 and 0.03, and is lost within 5 s at 0.02 and
#: 0.01 (``python examples/identify_synthetic.py DIR --sigma-acc S``; docs/decisions.md,
#: the observer).
SIGMA_ACC = 0.05
#: The observer's acceleration uncertainty for a calibrated model (within the +-5 % of the
#: robust design's mismatch set): the README's 200-run study holds 92, 103, 116 and 121
#: runs of examples/recommended_defaults.toml at 0.05, 0.02, 0.01 and 0.005
#: (``python examples/sigma_sweep.py``). The motion ``reproduce`` recommends uses it.
SIGMA_ACC_CALIBRATED = 0.01
#: The same with the observer's radius state (``[loop] observer_radius_std``), which
#: takes the model's largest error out of what sigma_acc must cover. Over 1200 of the
#: README's realistic runs of the recommended motions it holds 1196 against 1193 at 0.01
#: on the default robot, 1199 against 1195 on the second, 1193 against 1184 with the
#: flatter frame (``python examples/radius_estimation.py --q-i 5 --i-saturation 0.08
#: --seeds 0 1 2 3 4 5 --sigma-acc S``); with the mismatch doubled to +-10 % it is no
#: worse, 544 of 600 against 540 (the same with ``--seeds 0 1 2 --mismatch 0.1``;
#: docs/decisions.md, the observer).
SIGMA_ACC_RADIUS = 0.005
#: Realistic default of the offset-free observer's disturbance intensity (N m / sqrt(s)).
DISTURBANCE_SIGMA = 0.05
#: Smallest camera noise std the observer assumes (m).
CAMERA_NOISE_MIN = 1e-6
#: Prior std of the relative ball-radius error the observer estimates in the motion
#: ``reproduce`` recommends: a ball measured to about 5 %, the robust design's mismatch.
RADIUS_STD = 0.05
#: Largest ``radius_std``: the model's ball geometry at -50 % is another ball.
RADIUS_STD_MAX = 0.5
#: Largest ``|mismatch|`` of one plant parameter (a fraction).
MISMATCH_MAX = 0.5


@dataclass(frozen=True)
class Mismatch:
    """Relative error of the plant with respect to the controller's model (0.05 = +5 %)."""

    ball_mass: float = 0.0
    frame_inertia: float = 0.0
    ball_radius: float = 0.0
    ball_inertia: float = 0.0

    def __post_init__(self) -> None:
        for key in ("ball_mass", "frame_inertia", "ball_radius", "ball_inertia"):
            v = real(
                key,
                getattr(self, key),
                label=f"`loop.mismatch_{key}` (--mismatch)",
                lo=-MISMATCH_MAX,
                hi=MISMATCH_MAX,
                lo_open=True,
                hi_open=True,
                error=ValueError,
            )
            object.__setattr__(self, key, v)

    @property
    def is_zero(self) -> bool:
        return self.ball_mass == self.frame_inertia == self.ball_radius == self.ball_inertia == 0.0

    def apply(self, robot: Robot) -> Robot:
        """The plant as a :class:`Robot` (``robot`` itself without mismatch)."""
        if self.is_zero:
            return robot
        return self._checked(lambda: Robot(self.parameters(robot.params)))

    def parameters(self, params: RobotParameters) -> RobotParameters:
        """The plant's parameters (``params`` itself without mismatch)."""
        if self.is_zero:
            return params
        return self._checked(
            lambda: params.perturbed(
                ball_mass=self.ball_mass,
                frame_inertia=self.frame_inertia,
                ball_radius=self.ball_radius,
                ball_inertia=self.ball_inertia,
            )
        )

    def _checked(self, build: Callable[[], Any]) -> Any:
        """``build()``, with a parameter or geometry error named as this mismatch's."""
        try:
            return build()
        except ValueError as exc:
            raise ValueError(
                f"the mismatch (loop.mismatch_ball_mass = {self.ball_mass:g}, "
                f"loop.mismatch_frame_inertia = {self.frame_inertia:g}, "
                f"loop.mismatch_ball_radius = {self.ball_radius:g}, "
                f"loop.mismatch_ball_inertia = {self.ball_inertia:g}) gives a plant the ball "
                f"cannot roll on: {exc}; use a smaller mismatch"
            ) from exc


@dataclass(frozen=True)
class LoopOptions:
    """The closed loop's imperfections; ``None`` or 0 switches a part off.

    Parameters
    ----------
    duration : float
        Simulated time (s).
    control_rate : float
        Controller rate (Hz); the loop is always sampled (ZOH) in this simulator.
    camera_rate, camera_latency, camera_noise : float or None
        Camera frames per second, delay (s), position noise std (m). ``None``: the
        controller sees the true state (no observer).
    encoder_counts : int or None
        Frame encoder resolution; ``None``: exact ``theta``.
    torque_limit : float or None
        Saturation (N m).
    coulomb, viscous : float
        Axle friction of the plant (N m, N m s).
    coulomb_backward : float or None
        Coulomb friction while ``theta_dot < 0`` (N m); ``None``: ``coulomb`` (symmetric).
    mismatch : Mismatch
    mu : float or None
        Friction coefficient for the slip check.
    sigma_acc : float
        Acceleration uncertainty assumed by the observer (rad/s^2).
    disturbance_sigma : float or None
        Offset-free control: random-walk intensity (N m / sqrt(s)) of the disturbance
        torque the observer estimates and the loop subtracts; ``None`` or 0: off.
        Needs ``camera_rate``.
    radius_std : float or None
        The observer also estimates the ball radius, with this prior std of its relative
        error (0.05: 5 %), and uses the camera's radial distance as well as its angle
        (:mod:`butterfly_robot.control.observer`); ``None`` or 0: off. Needs
        ``camera_rate``.
    sample_dt : float
        Spacing of stored samples (s).
    seed : int
        Seed of the random generator (camera noise).
    progress : callable or None
        ``progress(t, duration)`` about every 0.5 s of wall time.
    check_contact : bool
        End the run when ``F_n <= 0`` (default True).
    record_measurements : bool
        Keep what the controller received and sent at every tick (encoder, camera
        frames with their capture times, torque) as the result's ``measurements``, a
        :class:`butterfly_robot.logs.RecordedRun` that ``replay`` reads back.
    compiled : bool or None
        Evaluate the plant, the sensors, the controller and the observer as compiled C;
        ``None`` (default): if a C compiler is found. The numbers are the same. The
        plant takes its parameters at run time: one library serves every plant.
    """

    duration: float = 20.0
    control_rate: float = 1000.0
    camera_rate: float | None = None
    camera_latency: float = 0.0
    camera_noise: float = 0.0
    encoder_counts: int | None = None
    torque_limit: float | None = None
    coulomb: float = 0.0
    viscous: float = 0.0
    coulomb_backward: float | None = None
    mismatch: Mismatch = field(default_factory=Mismatch)
    mu: float | None = None
    sigma_acc: float = SIGMA_ACC
    disturbance_sigma: float | None = None
    radius_std: float | None = None
    sample_dt: float = 0.01
    seed: int = 0
    progress: Callable[[float, float], None] | None = None
    compiled: bool | None = None
    check_contact: bool = True
    record_measurements: bool = False

    @classmethod
    def realistic(cls, **overrides: Any) -> LoopOptions:
        """All imperfections on, with the hardware values (see the module doc)."""
        base: dict[str, Any] = {
            "control_rate": 1000.0,
            "camera_rate": 120.0,
            "camera_latency": 0.008,
            "camera_noise": 0.5e-3,
            "encoder_counts": 8192,
            "torque_limit": 0.1,
            "coulomb": 2e-3,
            "viscous": 0.0,
            "mismatch": Mismatch(0.05, 0.05, 0.05),
            "disturbance_sigma": DISTURBANCE_SIGMA,
        }
        base.update(overrides)
        return cls(**base)

    def __post_init__(self) -> None:
        def name(key: str) -> str:
            # The same setting has three spellings; the message gives all that exist.
            spell = _SPELLINGS.get(key)
            if key == "duration":
                return "`duration` (--duration)"
            return f"`{key}` (`loop.{spell[0]}`, {spell[1]})" if spell else f"`{key}`"

        def num(key: str, **kw: Any) -> float:
            return real(key, getattr(self, key), error=ValueError, label=name(key), **kw)

        for key in ("duration", "sample_dt", "sigma_acc"):
            object.__setattr__(self, key, num(key, lo=0.0, lo_open=True))
        object.__setattr__(
            self, "control_rate", check_control_rate(self.control_rate, name("control_rate"))
        )
        for key in ("camera_noise", "coulomb", "viscous"):
            object.__setattr__(self, key, num(key, lo=0.0))
        latency = num("camera_latency", lo=0.0, hi=MAX_LATENCY_S)
        object.__setattr__(self, "camera_latency", latency)
        if self.coulomb_backward is not None:
            object.__setattr__(self, "coulomb_backward", num("coulomb_backward", lo=0.0))
        if self.duration / self.sample_dt > MAX_SAMPLES:
            raise ValueError(
                f"`duration` (--duration) = {self.duration:g} s stores "
                f"{self.duration / self.sample_dt:.3g} samples (one every `sample_dt` = "
                f"{self.sample_dt:g} s), more than {MAX_SAMPLES:g} (MAX_SAMPLES); shorten the "
                f"run to at most {MAX_SAMPLES * self.sample_dt:g} s or raise `sample_dt`"
            )
        ticks = self.duration * self.control_rate
        if ticks > MAX_TICKS:
            raise ValueError(
                f"`duration` (--duration) = {self.duration:g} s at {name('control_rate')} = "
                f"{self.control_rate:g} Hz is {ticks:.3g} control ticks, more than "
                f"{MAX_TICKS:.0e} (MAX_TICKS); shorten the run or lower the control rate"
            )
        if self.camera_rate is not None:
            rate = num("camera_rate", lo=0.0, lo_open=True)
            if rate > self.control_rate:
                raise ValueError(
                    f"{name('camera_rate')} = {rate:g} Hz exceeds {name('control_rate')} = "
                    f"{self.control_rate:g} Hz: the controller takes at most one camera "
                    f"frame per tick, so the camera rate must not exceed the control rate; "
                    f"raise the control rate or lower the camera rate"
                )
            object.__setattr__(self, "camera_rate", rate)
        if self.encoder_counts is not None:
            counts = integer(
                "encoder_counts",
                self.encoder_counts,
                lo=4,
                error=ValueError,
                label=name("encoder_counts"),
            )
            object.__setattr__(self, "encoder_counts", counts)
        if self.torque_limit is not None:
            object.__setattr__(self, "torque_limit", num("torque_limit", lo=0.0, lo_open=True))
        if self.disturbance_sigma is not None:
            ds = num("disturbance_sigma", lo=0.0)
            object.__setattr__(self, "disturbance_sigma", ds if ds > 0 else None)
        if self.disturbance_sigma is not None and self.camera_rate is None:
            raise ValueError(
                f"{name('disturbance_sigma')} (offset-free control) needs the observer, "
                f"which needs a camera: set {name('camera_rate')} or set "
                f"`disturbance_sigma` to 0"
            )
        if self.radius_std is not None:
            rs = num("radius_std", lo=0.0, hi=RADIUS_STD_MAX)
            object.__setattr__(self, "radius_std", rs if rs > 0 else None)
        if self.radius_std is not None and self.camera_rate is None:
            raise ValueError(
                f"{name('radius_std')} (the ball radius estimated) needs the observer, "
                f"which needs a camera: set {name('camera_rate')} or set `radius_std` to 0"
            )
        if self.mu is not None:
            mu = real("mu", self.mu, lo=0.0, error=ValueError, label="`mu` (--mu)")
            object.__setattr__(self, "mu", mu)
        seed = integer("seed", self.seed, lo=0, error=ValueError, label=name("seed"))
        object.__setattr__(self, "seed", seed)
        if not isinstance(self.mismatch, Mismatch):
            raise ValueError(f"`mismatch` must be a Mismatch, got {self.mismatch!r}")
        run_switches(self)
        if not isinstance(self.record_measurements, bool):
            raise ValueError(
                f"`record_measurements` must be True or False, got {self.record_measurements!r}"
            )

    def observer_settings(self) -> EKFSettings:
        """What the observer assumes: ``sigma_acc``, the camera noise (at least
        :data:`CAMERA_NOISE_MIN`: a perfect camera would make the update singular), the
        encoder (2^24 counts without one), ``disturbance_sigma`` and ``radius_std``."""
        return EKFSettings(
            self.sigma_acc,
            max(self.camera_noise, CAMERA_NOISE_MIN),
            self.encoder_counts or 2**24,
            self.disturbance_sigma,
            self.radius_std,
        )

    def describe(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("progress")
        return d


#: :class:`LoopOptions` field -> (``[loop]`` key, CLI flag), for messages.
_SPELLINGS = {
    "control_rate": ("control_rate_hz", "--control-rate"),
    "camera_rate": ("camera_rate_hz", "--camera-rate"),
    "camera_latency": ("camera_latency_s", "--camera-latency"),
    "camera_noise": ("camera_noise_m", "--camera-noise"),
    "encoder_counts": ("encoder_counts", "--encoder-counts"),
    "torque_limit": ("torque_limit_Nm", "--saturation"),
    "coulomb": ("coulomb_friction_Nm", "--coulomb"),
    "coulomb_backward": ("coulomb_friction_backward_Nm", "--coulomb-backward"),
    "viscous": ("viscous_friction_Nms", "--viscous"),
    "sigma_acc": ("observer_sigma_acc", "--sigma-acc"),
    "disturbance_sigma": ("observer_disturbance_sigma", "--disturbance-sigma"),
    "radius_std": ("observer_radius_std", "--radius-std"),
    "seed": ("seed", "--seed"),
}

#: ``[loop]`` config keys (units in the names) -> :class:`LoopOptions` fields.
LOOP_KEYS = {
    "control_rate_hz": "control_rate",
    "camera_rate_hz": "camera_rate",
    "camera_latency_s": "camera_latency",
    "camera_noise_m": "camera_noise",
    "encoder_counts": "encoder_counts",
    "torque_limit_Nm": "torque_limit",
    "coulomb_friction_Nm": "coulomb",
    "coulomb_friction_backward_Nm": "coulomb_backward",
    "viscous_friction_Nms": "viscous",
    "observer_sigma_acc": "sigma_acc",
    "observer_disturbance_sigma": "disturbance_sigma",
    "observer_radius_std": "radius_std",
    "seed": "seed",
}
#: ``[loop]`` keys that tune the observer or seed the noise without switching a part of
#: the loop on (a table of only these leaves the ideal loop ideal).
TUNING_KEYS = ("observer_sigma_acc", "observer_disturbance_sigma", "observer_radius_std", "seed")
_MISMATCH_KEYS = {
    "mismatch_ball_mass": "ball_mass",
    "mismatch_frame_inertia": "frame_inertia",
    "mismatch_ball_radius": "ball_radius",
    "mismatch_ball_inertia": "ball_inertia",
}


def loop_options(
    table: dict[str, Any] | None = None, *, realistic: bool = False, **overrides: Any
) -> LoopOptions:
    """:class:`LoopOptions` from a ``[loop]`` table, then keyword ``overrides``.

    With ``realistic=True`` every part starts at its realistic default; otherwise only
    the parts named in ``table`` or ``overrides`` are on.
    """
    kw: dict[str, Any] = {}
    base = LoopOptions.realistic() if realistic else LoopOptions()
    mm = asdict(base.mismatch)
    for key, value in (table or {}).items():
        if key in LOOP_KEYS:
            kw[LOOP_KEYS[key]] = value
        elif key in _MISMATCH_KEYS:
            mm[_MISMATCH_KEYS[key]] = float(value)
        else:
            raise ValueError(f"unknown key `loop.{key}`")
    if "mismatch" in overrides:
        mm = asdict(overrides.pop("mismatch"))
    kw.update({k: v for k, v in overrides.items() if v is not None})
    if realistic:
        return LoopOptions.realistic(mismatch=Mismatch(**mm), **kw)
    return LoopOptions(mismatch=Mismatch(**mm), **kw)
