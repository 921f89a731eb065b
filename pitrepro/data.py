"""Demonstrations: the CSV file format, the shipped demo and its generator.

File format: a CSV with the header ``t,x,y,z,qw,qx,qy,qz`` and one row per sample; ``t`` in seconds, uniformly
sampled; position in metres; orientation as a unit quaternion ``(w, x, y, z)``. :func:`load_demo` reports every
malformed file with one line naming the file, the line (the header is line 1) and the column.

Tool axis: a recorded demonstration gives the poses of the tool; the representation needs the object frame whose
x axis is the direction of motion. :func:`align_motion_axis` re-expresses the orientations so that a chosen tool
axis becomes the object x axis, ``q_obj = q_tool r`` with the constant ``r`` of :func:`tool_axis_quaternion`
(``q_tool = q_obj r̄`` gives the tool frame back, :func:`to_tool_frame`), and refuses a demonstration whose phase
covers under :data:`MIN_PHASE_COVERAGE` of its path, naming the tool axis the motion runs along.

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
from pitrepro.representation import (DEFAULT_GAMMA, DEFAULT_PHASE_SMOOTHING, MAX_N_BASIS, MIN_SAMPLES,  # noqa: F401
                                     check_n_basis, check_trajectory, encode, fitting_phase)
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


#: Largest magnitude accepted for a time stamp (s) and a position coordinate (m) in a demonstration file.
MAX_TIME = 1e9
MAX_POSITION = 1e3
#: Range of the sampling interval accepted from a file, s.
DT_RANGE = (1e-6, 10.0)
#: Relative deviation of one time step from the median step accepted by :func:`load_demo`.
DT_TOLERANCE = 0.01


def _header_problem(header):
    """One sentence naming the first column of ``header`` that differs from :data:`HEADER`."""
    expected = ",".join(HEADER)
    for column, name in enumerate(HEADER):
        if column >= len(header):
            break
        if header[column] != name:
            return f"header column {column + 1} is {header[column][:20]!r}, expected {name!r} (header {expected})"
    return f"the header has {len(header)} columns, expected {len(HEADER)} ({expected})"


def _number_table(rows, where):
    """``rows`` (list of (line number, list of str)) as a float array (R, 8); ``ValueError`` naming the field."""
    try:
        return np.array([fields for _, fields in rows], dtype=float)
    except ValueError:
        pass
    for line, fields in rows:
        for column, text in zip(HEADER, fields):
            try:
                float(text)
            except ValueError:
                raise ValueError(f"{where}, line {line}, column {column}: {text.strip()[:40]!r} is not a number") \
                    from None
    raise ValueError(f"{where}: cannot parse the rows as numbers")  # pragma: no cover (float() agreed with numpy)


def parse_demo(text: str, where: str = "demonstration") -> Demo:
    """Parse and validate the text of a demonstration CSV (see the module docstring for the format).

    Every problem raises ``ValueError`` with one line that names ``where`` and the offending line number (the
    header is line 1) and column. Blank lines are skipped.

    Raises
    ------
    ValueError
        For an empty file, a wrong header, no data rows, rows of the wrong length, text in a number field, NaN or
        inf, values out of range (``|t| <= MAX_TIME``, ``|x|, |y|, |z| <= MAX_POSITION``), time stamps that do
        not increase or are not uniformly spaced (within ``DT_TOLERANCE`` of the median step, which must lie in
        ``DT_RANGE``), fewer than ``MIN_SAMPLES`` rows, or quaternions whose norm is off 1 by more than
        :data:`pitrepro.quaternion.UNIT_TOLERANCE`.
    """
    # lines end in \n (or \r\n); numbered as an editor shows them
    lines = [(number, line) for number, line in enumerate(text.split("\n"), start=1) if line.strip()]
    if not lines:
        raise ValueError(f"{where} is empty (expected the header {','.join(HEADER)} and one row per sample)")
    header_line, header_text = lines[0]
    header = [h.strip() for h in header_text.split(",")]
    if header != HEADER:
        raise ValueError(f"{where}, line {header_line}: {_header_problem(header)}")
    rows = [(number, line.split(",")) for number, line in lines[1:]]
    if not rows:
        raise ValueError(f"{where} has the header but no data rows")
    for number, fields in rows:
        if len(fields) != len(HEADER):
            raise ValueError(f"{where}, line {number}: {len(fields)} columns, expected {len(HEADER)} "
                             f"({','.join(HEADER)})")
    table = _number_table(rows, where)
    lines_of = np.array([number for number, _ in rows])
    bad = ~np.isfinite(table)
    if np.any(bad):
        row, column = np.argwhere(bad)[0]
        raise ValueError(f"{where}, line {lines_of[row]}, column {HEADER[column]}: {table[row, column]} is not a "
                         f"finite number")
    limits = np.array([MAX_TIME] + [MAX_POSITION] * 3 + [np.inf] * 4)
    far = np.abs(table) > limits
    if np.any(far):
        row, column = np.argwhere(far)[0]
        raise ValueError(f"{where}, line {lines_of[row]}, column {HEADER[column]}: {table[row, column]:.6g} is out of "
                         f"range (|{HEADER[column]}| <= {limits[column]:g} {'s' if column == 0 else 'm'})")
    if len(table) < MIN_SAMPLES:
        raise ValueError(f"{where}: a demonstration needs at least {MIN_SAMPLES} samples, got {len(table)} row(s)")
    norms = np.linalg.norm(table[:, 4:8], axis=1)
    off = np.abs(norms - 1.0) > Q.UNIT_TOLERANCE
    if np.any(off):
        row = int(np.argmax(off))
        raise ValueError(f"{where}, line {lines_of[row]}, columns qw,qx,qy,qz: the quaternion has norm "
                         f"{norms[row]:.6g}, not a unit quaternion (tolerance {Q.UNIT_TOLERANCE:g})")
    t = table[:, 0]
    steps = np.diff(t)
    if np.any(steps <= 0):
        row = int(np.argmax(steps <= 0)) + 1
        raise ValueError(f"{where}, line {lines_of[row]}, column t: time stamps must increase strictly "
                         f"({t[row]:.9g} s after {t[row - 1]:.9g} s)")
    dt = float(np.median(steps))
    if not DT_RANGE[0] <= dt <= DT_RANGE[1]:
        raise ValueError(f"{where}, column t: the sampling interval {dt:.3g} s is outside [{DT_RANGE[0]:g}, "
                         f"{DT_RANGE[1]:g}] s")
    worst = int(np.argmax(np.abs(steps - dt)))
    if abs(steps[worst] - dt) > DT_TOLERANCE * dt:
        raise ValueError(f"{where}, line {lines_of[worst + 1]}, column t: time stamps must be uniformly spaced (this "
                         f"step is {steps[worst]:.6g} s, the median step {dt:.6g} s)")
    positions, quaternions = check_trajectory(table[:, 1:4], table[:, 4:8])
    return Demo(t=t, positions=positions, quaternions=quaternions, dt=dt)


def load_demo(path_or_name) -> Demo:
    """Read a demonstration CSV, or a shipped demo by name (``"ring_on_wire"``), validated by :func:`parse_demo`.

    Raises
    ------
    ValueError
        For a missing file, a directory, a file that is not UTF-8 text, and every problem :func:`parse_demo`
        finds; the message is one line naming the file, the line and the column.
    """
    path = Path(path_or_name)
    if not path.suffix and not path.exists():
        path = data_dir() / f"{path_or_name}.csv"
    if not path.exists():
        raise ValueError(f"no demonstration file {path}")
    if not path.is_file():
        raise ValueError(f"{path} is not a file")
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise ValueError(f"cannot read {path}: {error.strerror or error}") from None
    nul = raw.find(b"\0")
    if nul >= 0:
        raise ValueError(f"{path} is not a text CSV file (a NUL byte at byte {nul})")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        raise ValueError(f"{path} is not a text CSV file (not UTF-8 at byte {error.start})") from None
    return parse_demo(text, str(path))


# ------------------------------------------------------------------ the tool axis of motion

#: Tool axes a demonstration may move along (``--axis`` of ``python -m pitrepro fit``).
TOOL_AXES = ("x", "y", "z", "-x", "-y", "-z")
#: Smallest share of the path length that the phase along the chosen axis must cover (:func:`align_motion_axis`).
MIN_PHASE_COVERAGE = 0.05
#: Below this share the command line warns that much of the motion is not along the chosen axis.
WARN_PHASE_COVERAGE = 0.5

# rotation vectors of the smallest rotation taking e_x to each axis (for -x, half a turn about z)
_AXIS_ROTATION_VECTORS = {
    "x": (0.0, 0.0, 0.0), "-x": (0.0, 0.0, np.pi),
    "y": (0.0, 0.0, np.pi / 2), "-y": (0.0, 0.0, -np.pi / 2),
    "z": (0.0, -np.pi / 2, 0.0), "-z": (0.0, np.pi / 2, 0.0),
}


def tool_axis_quaternion(axis: str) -> np.ndarray:
    """Orientation ``r`` (4,) of the object frame in the tool frame when the tool ``axis`` is the object x axis.

    ``r`` is the smallest rotation with ``R(r) e_x = axis`` (for ``"-x"`` half a turn about z): identity for
    ``"x"``, +-90 deg about z for ``"y"``/``"-y"``, -+90 deg about y for ``"z"``/``"-z"``. A demonstration recorded
    as tool orientations ``q_tool`` becomes the object orientations ``q_obj = q_tool r`` (a constant
    right-multiplication, so the positions, the path and every invariance other than ``omega``'s coordinates stay
    the same); a pose of the object frame (a policy rollout) goes back to the tool frame as ``q_tool = q_obj r̄``
    (:func:`to_tool_frame`).
    """
    if axis not in _AXIS_ROTATION_VECTORS:
        raise ValueError(f"tool axis must be one of {', '.join(TOOL_AXES)}, got {axis!r}")
    return Q.from_rotation_vector(_AXIS_ROTATION_VECTORS[axis])


def to_object_frame(demo: Demo, axis: str) -> Demo:
    """The demonstration with its orientations re-expressed so that the tool ``axis`` is the object x axis."""
    r = tool_axis_quaternion(axis)
    return Demo(t=demo.t, positions=demo.positions, quaternions=Q.canonical(Q.multiply(demo.quaternions, r)),
                dt=demo.dt)


def to_tool_frame(quaternions, axis: str) -> np.ndarray:
    """Object-frame orientations (4,) or (N, 4) back in the tool frame: ``q_tool = q_obj r̄`` (see
    :func:`tool_axis_quaternion`)."""
    return Q.multiply(quaternions, Q.conjugate(tool_axis_quaternion(axis)))


def _smoothed_steps(demo: Demo, smoothing: float) -> np.ndarray:
    """Position steps (T-1, 3) in the frame of the previous sample, after a Gaussian low-pass of ``smoothing`` s."""
    from scipy.ndimage import gaussian_filter1d

    p = demo.positions
    if smoothing > 0:
        p = gaussian_filter1d(p, smoothing / demo.dt, axis=0, mode="nearest")
    return Q.rotate(Q.conjugate(demo.quaternions[:-1]), np.diff(p, axis=0))


def dominant_tool_axis(demo: Demo, smoothing: float = DEFAULT_PHASE_SMOOTHING):
    """The tool axis the demonstrated translation runs along, and the share of the path length it covers.

    Sums the (low-pass filtered) position steps expressed in the tool frame of the previous sample; the axis is
    the largest component of that sum with its sign.

    Returns
    -------
    axis : str
        One of :data:`TOOL_AXES`.
    share : float
        That component divided by the path length (1 for a motion exactly along the axis; 0 without motion).
    """
    steps = _smoothed_steps(demo, smoothing)
    total = steps.sum(axis=0)
    index = int(np.argmax(np.abs(total)))
    path = float(np.linalg.norm(steps, axis=1).sum())
    axis = ("-" if total[index] < 0 else "") + "xyz"[index]
    return axis, (abs(float(total[index])) / path if path > 0 else 0.0)


def phase_coverage(demo: Demo, gamma: float = DEFAULT_GAMMA, smoothing: float = DEFAULT_PHASE_SMOOTHING) -> float:
    """Share of the path that the fitting phase covers: ``s_end / sum(|Δp| + γ |ω| Δt)``, in [0, 1] up to noise.

    The phase (:func:`pitrepro.representation.fitting_phase`) counts only the translation along the object x
    axis; the path counts all of it. Both are computed on invariances low-pass filtered over ``smoothing`` s, so
    that sensor noise does not inflate the path. A demonstration that rotates only has a coverage near 1.
    """
    if not (np.isfinite(gamma) and gamma >= 0):
        raise ValueError(f"gamma must be a finite number >= 0, got {gamma!r}")
    from scipy.ndimage import gaussian_filter1d

    inv = encode(demo.positions, demo.quaternions, demo.dt, gamma)
    omega = inv.omega
    if smoothing > 0:
        omega = gaussian_filter1d(omega, smoothing / demo.dt, axis=0, mode="nearest")
    path = (np.linalg.norm(_smoothed_steps(demo, smoothing), axis=1).sum()
            + gamma * np.linalg.norm(omega, axis=1).sum() * demo.dt)
    if not path > 0:
        raise ValueError("the demonstration does not move (its path length is zero)")
    return float(fitting_phase(inv, smoothing)[-1] / path)


def align_motion_axis(demo: Demo, axis: str = "x", gamma: float = DEFAULT_GAMMA,
                      minimum: float = MIN_PHASE_COVERAGE):
    """Re-express a tool-frame demonstration along the tool ``axis`` and check that the phase covers its path.

    Parameters
    ----------
    demo : Demo
        Orientations of the tool frame.
    axis : str
        Tool axis of the motion, one of :data:`TOOL_AXES`; it becomes the object x axis
        (:func:`to_object_frame`).
    gamma : float
        Weight of rotation in the phase, m/rad.
    minimum : float
        Smallest :func:`phase_coverage` accepted.

    Returns
    -------
    demo : Demo
        Object-frame demonstration.
    coverage : float
        Its :func:`phase_coverage`.

    Raises
    ------
    ValueError
        When the phase covers less than ``minimum`` of the path, naming the tool axis the motion is along.
    """
    aligned = to_object_frame(demo, axis)
    coverage = phase_coverage(aligned, gamma)
    if coverage < minimum:
        along, share = dominant_tool_axis(demo)
        raise ValueError(f"along tool axis {axis} the phase covers only {100 * coverage:.1f} % of the path "
                         f"(minimum {100 * minimum:g} %): the motion is along tool axis {along} "
                         f"({100 * share:.0f} % of the path); use axis {along}")
    return aligned, coverage


#: Most basis functions a policy may have (the fit builds a dense (T-1) x n_basis matrix).
def write_shipped_demo() -> Path:
    """Regenerate ``data/ring_on_wire.csv`` from :func:`ring_on_wire_demo`."""
    return save_demo(data_dir() / "ring_on_wire.csv", ring_on_wire_demo())
