"""``neurotrack paper [--json PATH] [--out DIR] [--no-figures]``: the paper's section 3.

Runs the scenarios of Yuan, Yang and Mittal's section 3 with the commands applied
directly to the robot (ideal actuators), as the paper's figures do:

* ``straight``: line y = 5, desired start (0, 5, 0), v0 = 1; robot (0, 3.2, 0);
  neural A = 5, B = D = 3, k2 = 5, k3 = 2, tau = 0.5 (Fig 3);
* ``circle``: x^2 + y^2 = 1, vd = wd = 1; robot (0, -0.6, 0); neural
  A = 5, B = D = 3, k2 = 2, k3 = 4, tau = 0.05 (Fig 4);
* ``circle_backstepping``: the same circle with eq 26, c1 = 10, c2 = 2, c3 = 4 (Fig 5);
* ``circle_lag``: ``circle`` on a rover with first-order actuator lag k = 5 1/s
  (eqs 20-21), to show what the ideal-actuator figures leave out;

plus the other reading of the circle's start (``*_from_pose``, see below), a
sudden tracking error on the line (``straight_jump*``: the desired point jumps 1 m
ahead and 0.5 m left at t = 6 s), neural vs backstepping, and the neural runs again
with the bounded-turn kind (``*_bounded``: the same gains, turn neuron Aw = Bw = 10).
dt = 0.01 s, 10 s.
The paper prints the desired start of the circle as "(1, 0, 0)",
which is not tangent to x^2 + y^2 = 1 (the tangent heading at (1, 0) is pi/2).
Our main reading keeps the stated circle and starts the desired point at (1, 0)
with the tangent heading pi/2; the other reading keeps the pose (1, 0, 0) and
v = w = 1, which traces the unit circle centred on (1, 1). Both are run.

Prints the metrics table; ``--json`` writes the records (schema of
:mod:`.offline`); figures like the paper's Figs 3 to 5 go to ``--out`` (default
``docs/figures``) unless ``--no-figures``.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from neurotrack.closedloop import Trajectory
from neurotrack.geometry import DesiredState, Pose
from neurotrack.reference import CircleReference, LineReference, Reference
from neurotrack.rover import RoverParams

from .offline import run_and_tabulate, write_json
from .scenario import Scenario

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_NO_MATPLOTLIB = 0, 1, 2, 3
DT_S, DURATION_S = 0.01, 10.0
LAG_K = 5.0  # [1/s]: our choice; the paper's figures assume ideal actuators
PRIMARY = ("straight", "circle", "circle_backstepping", "circle_lag")

_NEURAL_LINE = (("a", 5.0), ("b", 3.0), ("d", 3.0), ("k2", 5.0), ("k3", 2.0), ("tau_s", 0.5))
_NEURAL_CIRCLE = (("a", 5.0), ("b", 3.0), ("d", 3.0), ("k2", 2.0), ("k3", 4.0), ("tau_s", 0.05))
_BACKSTEPPING = (("c1", 10.0), ("c2", 2.0), ("c3", 4.0), ("tau_s", 0.05))
# On the line, backstepping gets the neural run's lateral/heading gains (c2 = k2, c3 = k3),
# as the paper does on the circle.
_BACKSTEPPING_LINE = (("c1", 10.0), ("c2", 5.0), ("c3", 2.0), ("tau_s", 0.5))
# The bounded-turn kind (neurotrack.trackers_bounded) with the same gains, plus its turn
# neuron: Aw = Bw = 10 (the defaults).
_TURN = (("a_w", 10.0), ("b_w", 10.0))
_BOUNDED_LINE = _NEURAL_LINE + _TURN
_BOUNDED_CIRCLE = _NEURAL_CIRCLE + _TURN
JUMP_AT_S = 6.0
JUMP_M = (1.0, 0.5)  # the desired point jumps 1 m ahead and 0.5 m left at JUMP_AT_S


@dataclass(frozen=True, slots=True)
class SteppedReference:
    """A reference whose desired point jumps by (dx, dy) [m] at ``step_s`` [s].

    This is the paper's "sudden tracking error" (section 1, conclusions): the
    desired pose moves discontinuously, as it does when a new target is set or a
    pose fix jumps. The cross-track error is measured from the shifted path.
    """

    base: LineReference
    step_s: float
    dx_m: float
    dy_m: float

    @property
    def duration_s(self) -> float:
        """Unbounded, as the base line."""
        return self.base.duration_s

    def sample(self, t: float) -> DesiredState:
        """The base line's desired state, shifted from ``step_s`` on."""
        d = self.base.sample(t)
        if t < self.step_s:
            return d
        return DesiredState(d.x + self.dx_m, d.y + self.dy_m, d.theta, d.v, d.w)

    def cross_track_m(self, x: float, y: float) -> float:
        """Distance [m] from the path: the base ray up to the jump, the shifted ray after."""
        start, s_jump = self.base.start, self.base.speed_mps * self.step_s
        c, s = math.cos(start.theta), math.sin(start.theta)

        def ray_distance(ox: float, oy: float, before: bool) -> float:
            along = (x - ox) * c + (y - oy) * s
            along = min(along, s_jump) if before else max(along, s_jump)
            return math.hypot(x - ox - along * c, y - oy - along * s)

        return min(ray_distance(start.x, start.y, True),
                   ray_distance(start.x + self.dx_m, start.y + self.dy_m, False))


def paper_scenarios() -> list[Scenario]:
    """The runs of ``neurotrack paper``, main reading first (see the module docstring)."""
    ideal, lagged = RoverParams(), RoverParams(lag_k=LAG_K)
    tangent = CircleReference((0.0, 0.0), 1.0, 1.0, 0.0, "ccw")
    from_pose = CircleReference.from_start_pose(Pose(1.0, 0.0, 0.0), 1.0, 1.0)
    robot_circle = Pose(0.0, -0.6, 0.0)

    def run(name: str, start: Pose, ref: Reference, kind: str,
            gains: tuple[tuple[str, float], ...], rover: RoverParams = ideal) -> Scenario:
        return Scenario(name, DT_S, DURATION_S, start, ref, kind, gains, rover)

    line = LineReference(Pose(0.0, 5.0, 0.0), 1.0)
    jump = SteppedReference(line, JUMP_AT_S, *JUMP_M)
    return [
        run("straight", Pose(0.0, 3.2, 0.0), line, "neural", _NEURAL_LINE),
        run("circle", robot_circle, tangent, "neural", _NEURAL_CIRCLE),
        run("circle_backstepping", robot_circle, tangent, "backstepping", _BACKSTEPPING),
        run("circle_lag", robot_circle, tangent, "neural", _NEURAL_CIRCLE, lagged),
        run("circle_from_pose", robot_circle, from_pose, "neural", _NEURAL_CIRCLE),
        run("circle_from_pose_backstepping", robot_circle, from_pose, "backstepping",
            _BACKSTEPPING),
        run("straight_jump", Pose(0.0, 3.2, 0.0), jump, "neural", _NEURAL_LINE),
        run("straight_jump_backstepping", Pose(0.0, 3.2, 0.0), jump, "backstepping",
            _BACKSTEPPING_LINE),
        run("straight_bounded", Pose(0.0, 3.2, 0.0), line, "neural_bounded", _BOUNDED_LINE),
        run("circle_bounded", robot_circle, tangent, "neural_bounded", _BOUNDED_CIRCLE),
        run("circle_lag_bounded", robot_circle, tangent, "neural_bounded", _BOUNDED_CIRCLE,
            lagged),
        run("circle_from_pose_bounded", robot_circle, from_pose, "neural_bounded",
            _BOUNDED_CIRCLE),
        run("straight_jump_bounded", Pose(0.0, 3.2, 0.0), jump, "neural_bounded",
            _BOUNDED_LINE),
    ]


_TITLES = {
    "straight": "Tracking a straight path, neural controller (cf. paper Fig 3)",
    "circle": "Tracking a circular path, neural controller (cf. paper Fig 4)",
    "circle_backstepping": "Circular path, backstepping c1=10 c2=2 c3=4 (cf. paper Fig 5)",
    "circle_lag": f"Circular path, neural controller, actuator lag k = {LAG_K:g} 1/s",
    "circle_from_pose": "Circle read as leaving the pose (1, 0, 0): neural controller",
    "circle_from_pose_backstepping": "Circle read as leaving the pose (1, 0, 0): backstepping",
    "straight_jump": "Straight path, desired point jumps (+1 m, +0.5 m) at 6 s: neural",
    "straight_jump_backstepping": "Straight path, desired point jumps at 6 s: backstepping",
    "straight_bounded": "Straight path, neural_bounded (turn neuron Aw = Bw = 10)",
    "circle_bounded": "Circular path, neural_bounded (turn neuron Aw = Bw = 10)",
    "circle_lag_bounded": f"Circular path, neural_bounded, actuator lag k = {LAG_K:g} 1/s",
    "circle_from_pose_bounded": "Circle read as leaving the pose (1, 0, 0): neural_bounded",
    "straight_jump_bounded": "Straight path, desired point jumps at 6 s: neural_bounded",
}


def write_figures(runs: dict[str, Trajectory], out_dir: Path) -> list[Path]:
    """One four-panel PNG per run plus two comparisons; returns the files written.

    Raises:
        FiguresUnavailableError: matplotlib is missing.
    """
    from .figures import comparison_figure, tracking_figure

    written = [
        tracking_figure(run, _TITLES.get(name, name), out_dir / f"paper_{name}.png")
        for name, run in runs.items()
    ]
    written.append(comparison_figure(
        [("neural", runs["circle"]), ("backstepping", runs["circle_backstepping"]),
         ("neural, lag", runs["circle_lag"]), ("neural_bounded", runs["circle_bounded"])],
        "Circle x^2 + y^2 = 1 (tangent start): neural vs backstepping",
        out_dir / "paper_circle_comparison.png",
    ))
    written.append(comparison_figure(
        [("neural", runs["circle_from_pose"]),
         ("backstepping", runs["circle_from_pose_backstepping"])],
        "Circle leaving the pose (1, 0, 0), centre (1, 1): neural vs backstepping",
        out_dir / "paper_circle_from_pose_comparison.png",
    ))
    written.append(comparison_figure(
        [("neural", runs["straight_jump"]), ("backstepping", runs["straight_jump_backstepping"]),
         ("neural_bounded", runs["straight_jump_bounded"])],
        "Sudden tracking error: the desired point jumps 1 m ahead, 0.5 m left at t = 6 s",
        out_dir / "paper_jump_comparison.png",
    ))
    return written


def _parser(command: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=f"neurotrack {command}",
        description="Reproduce the paper's section 3: metrics table, JSON and figures.",
    )
    parser.add_argument("--json", type=Path, metavar="PATH", help="write the metrics as JSON")
    parser.add_argument("--out", type=Path, metavar="DIR", default=Path("docs/figures"),
                        help="directory for the PNG figures (default: docs/figures)")
    parser.add_argument("--no-figures", action="store_true",
                        help="skip the figures (works without matplotlib)")
    return parser


def main(command: str, argv: list[str]) -> int:
    """Entry point of ``neurotrack paper``; returns the exit status."""
    try:
        args = _parser(command).parse_args(argv)
    except SystemExit as exc:
        return EXIT_OK if exc.code == 0 else EXIT_BAD_INPUT
    runs, records = run_and_tabulate(paper_scenarios())
    try:
        if args.json is not None:
            write_json(args.json, records)
        if not args.no_figures:
            from .figures import FiguresUnavailableError

            try:
                written = write_figures(dict(runs), args.out)
            except FiguresUnavailableError as exc:
                print(f"neurotrack {command}: {exc} (or use --no-figures)", file=sys.stderr)
                return EXIT_NO_MATPLOTLIB
            print(f"\nfigures: {', '.join(str(p) for p in written)}")
    except OSError as exc:
        print(f"neurotrack {command}: cannot write output: {exc}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK
