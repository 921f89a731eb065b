"""Demonstrations: the CSV file format, the shipped demo and its generator.

File format: a CSV with the header ``t,x,y,z,qw,qx,qy,qz`` and one row per sample; ``t`` in seconds, uniformly
sampled; position in metres; orientation as a unit quaternion ``(w, x, y, z)``.

The shipped demonstration ``ring_on_wire`` (``data/ring_on_wire.csv``) is analytic: a ring slid along a curved
rigid wire (a straight part, a quarter circle, a straight part) with a minimum-jerk speed profile, a short pause,
then screwed two turns onto a thread at the wire's end, with small sensor noise. :func:`ring_on_wire_demo`
regenerates it bit for bit.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pitrepro import quaternion as Q
from pitrepro.config import data_dir
from pitrepro.representation import MIN_SAMPLES, check_trajectory
from pitrepro.wire import Arc, Line, Wire

HEADER = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"]


@dataclass
class Demo:
    """A sampled demonstration: ``t`` (T,), ``positions`` (T, 3), ``quaternions`` (T, 4), sampling ``dt``."""

    t: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    dt: float


@dataclass(frozen=True)
class RingDemoParameters:
    """Parameters of the analytic ring-on-a-wire demonstration."""

    dt: float = 1e-3  #: sampling interval, s (1 kHz)
    slide_duration: float = 4.0  #: time to slide along the wire, s
    pause: float = 0.3  #: pause between sliding and screwing, s
    screw_duration: float = 2.5  #: time to screw, s
    hold: float = 0.2  #: rest at the end, s
    screw_turns: float = 2.0  #: turns about the wire at the thread
    thread_pitch: float = 0.0015  #: advance per turn, m
    position_noise: float = 5e-6  #: standard deviation of the position noise, m
    orientation_noise: float = 5e-5  #: standard deviation of the orientation noise, rad
    seed: int = 7

    def __post_init__(self):
        for name in ("dt", "slide_duration", "screw_duration"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"RingDemoParameters.{name} must be positive, got {value!r}")
        for name in ("pause", "hold", "screw_turns", "thread_pitch", "position_noise", "orientation_noise"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"RingDemoParameters.{name} must be >= 0, got {value!r}")


def demo_wire() -> Wire:
    """The wire of the shipped demonstration, at its pose in the robot base frame.

    A 0.12 m straight part, a quarter circle of radius 0.15 m, and a 0.05 m straight part that ends in the
    thread. The curve is placed in front of the robot, tilted so that the motion is fully three-dimensional.
    """
    segments = [Line(0.12), Arc(0.15 * np.pi / 2, 0.15, bend=0.4), Line(0.05)]
    start_q = Q.normalize(Q.multiply(Q.exp([0.0, 0.0, 0.5 * 0.6]), Q.exp([0.5 * 0.25, 0.0, 0.0])))
    return Wire(segments, position=(0.40, -0.20, 0.25), quaternion=start_q)


def _minimum_jerk(tau):
    """Minimum-jerk profile ``10τ³ - 15τ⁴ + 6τ⁵`` on ``τ ∈ [0, 1]`` (a human-like reaching profile)."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


def ring_on_wire_demo(params: RingDemoParameters = RingDemoParameters(), wire: Wire | None = None) -> Demo:
    """Generate the ring-on-a-wire demonstration (slide, pause, screw, hold) with sensor noise.

    Returns
    -------
    Demo
        Object-frame poses of the ring: x axis along the wire, the screw turning about it.
    """
    wire = demo_wire() if wire is None else wire
    rng = np.random.default_rng(params.seed)
    total = params.slide_duration + params.pause + params.screw_duration + params.hold
    t = np.arange(int(round(total / params.dt)) + 1) * params.dt
    screw_advance = params.screw_turns * params.thread_pitch
    slide_end = wire.length - screw_advance
    # arc length: slide with a minimum-jerk profile, then the screw's advance along the thread
    t_screw = params.slide_duration + params.pause
    screw_progress = _minimum_jerk((t - t_screw) / params.screw_duration)
    sigma = slide_end * _minimum_jerk(t / params.slide_duration) + screw_advance * screw_progress
    # rotation about the wire during the screw
    psi = 2.0 * np.pi * params.screw_turns * screw_progress
    p, q_wire = wire.frame(sigma)
    q = Q.multiply(q_wire, Q.exp(np.outer(0.5 * psi, [1.0, 0.0, 0.0])))
    # sensor noise: position jitter and a small random rotation per sample
    p = p + rng.normal(scale=params.position_noise, size=p.shape)
    q = Q.multiply(q, Q.from_rotation_vector(rng.normal(scale=params.orientation_noise, size=(len(t), 3))))
    return Demo(t=t, positions=p, quaternions=Q.canonical(q), dt=params.dt)


def save_demo(path, demo: Demo) -> Path:
    """Write a demonstration CSV (header ``t,x,y,z,qw,qx,qy,qz``)."""
    path = Path(path)
    table = np.column_stack([demo.t, demo.positions, demo.quaternions])
    np.savetxt(path, table, delimiter=",", header=",".join(HEADER), comments="", fmt="%.10f")
    return path


def load_demo(path_or_name) -> Demo:
    """Read a demonstration CSV, or a shipped demo by name (``"ring_on_wire"``).

    Raises
    ------
    ValueError
        For a wrong header, rows of the wrong length, non-numeric values, NaN, non-uniform or non-increasing
        time stamps, too few samples, or quaternions off unit norm by more than 1e-3.
    """
    path = Path(path_or_name)
    if not path.suffix and not path.exists():
        path = data_dir() / f"{path_or_name}.csv"
    if not path.exists():
        raise ValueError(f"no demonstration file {path}")
    with open(path) as handle:
        header = [h.strip() for h in handle.readline().strip().split(",")]
    if header != HEADER:
        raise ValueError(f"{path}: header must be {','.join(HEADER)}, got {','.join(header)}")
    try:
        table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as error:
        raise ValueError(f"{path}: cannot parse the rows: {error}") from None
    if table.shape[1] != len(HEADER):
        raise ValueError(f"{path}: rows must have {len(HEADER)} columns, got {table.shape[1]}")
    if len(table) < MIN_SAMPLES:
        raise ValueError(f"{path}: a demonstration needs at least {MIN_SAMPLES} samples, got {len(table)}")
    if not np.all(np.isfinite(table)):
        raise ValueError(f"{path}: contains NaN or inf")
    t = table[:, 0]
    steps = np.diff(t)
    dt = float(np.median(steps))
    if not dt > 0 or np.any(steps <= 0):
        raise ValueError(f"{path}: time stamps must increase strictly")
    worst = int(np.argmax(np.abs(steps - dt)))
    if abs(steps[worst] - dt) > 0.01 * dt:
        raise ValueError(f"{path}: time stamps must be uniformly spaced (step {worst + 1} is {steps[worst]:.3g} s, "
                         f"the median step {dt:.3g} s)")
    positions, quaternions = check_trajectory(table[:, 1:4], table[:, 4:8])
    return Demo(t=t, positions=positions, quaternions=quaternions, dt=dt)


def write_shipped_demo() -> Path:
    """Regenerate ``data/ring_on_wire.csv`` from :func:`ring_on_wire_demo`."""
    return save_demo(data_dir() / "ring_on_wire.csv", ring_on_wire_demo())
