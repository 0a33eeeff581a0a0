"""The keyframe pose graph, solved by Open3D's global optimisation on planar 4x4 transforms.

Nodes hold keyframe poses in the map frame; an edge (i, j, T) says keyframe i seen from j is T
(Open3D's convention: T maps points of node i's frame into node j's). Sequential edges are
certain; loop closures are `uncertain`, so Open3D's line process can switch off one that the
rest of the graph contradicts.

Information is a 6x6 in Open3D's order (roll, pitch, yaw, x, y, z). Roll, pitch and z never
leave 0 for planar data and only need a positive weight; Open3D reads the z entry as the edge's
correspondence count when it scales the line process, so `Z_WEIGHT` and `line_process_m` together
set how large a loop residual (in sigmas squared) prunes the edge.

Open3D assembles the Hessian densely ((6 n)^2 doubles for n nodes) before its sparse solve, so
the caller keeps keyframes sparse (hundreds, not thousands).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from common.geometry import wrap_angle
from common.o3d import o3d
from services.mapper.scanmatch import Pose, se2_from_matrix, se2_matrix

Z_WEIGHT = 1.0
_FLAT_WEIGHT = 1e4  # roll and pitch: planar data, any positive weight keeps H regular


def information(sigma_xy_m: float, sigma_theta_rad: float) -> np.ndarray:
    return np.diag(
        [
            _FLAT_WEIGHT,
            _FLAT_WEIGHT,
            1.0 / sigma_theta_rad**2,
            1.0 / sigma_xy_m**2,
            1.0 / sigma_xy_m**2,
            Z_WEIGHT,
        ]
    )


class PoseGraph:
    def __init__(self, line_process_m: float = 5.0, max_iterations: int = 60) -> None:
        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        self.graph = o3d.pipelines.registration.PoseGraph()
        self.line_process_m = line_process_m
        self.max_iterations = max_iterations
        self.loop_edges = 0
        self.optimise_ms: list[float] = []

    def __len__(self) -> int:
        return len(self.graph.nodes)

    def add_node(self, pose: Pose) -> int:
        self.graph.nodes.append(o3d.pipelines.registration.PoseGraphNode(se2_matrix(pose)))
        return len(self.graph.nodes) - 1

    def add_edge(self, i: int, j: int, i_in_j: Pose, info: np.ndarray, loop: bool) -> None:
        """Keyframe i's pose seen from keyframe j (j^-1 . i)."""
        self.graph.edges.append(
            o3d.pipelines.registration.PoseGraphEdge(i, j, se2_matrix(i_in_j), info, uncertain=loop)
        )
        self.loop_edges += int(loop)

    def pose(self, i: int) -> Pose:
        return se2_from_matrix(np.asarray(self.graph.nodes[i].pose))

    def set_pose(self, i: int, pose: Pose) -> None:
        self.graph.nodes[i].pose = se2_matrix(pose)

    def snapshot(self) -> GraphSnapshot:
        """Nodes and edges as plain arrays: picklable, to optimise in another process (Open3D
        holds the GIL while it optimises, seconds on a few hundred keyframes)."""
        return GraphSnapshot(
            np.array([np.asarray(n.pose) for n in self.graph.nodes]),
            [
                (
                    e.source_node_id,
                    e.target_node_id,
                    np.asarray(e.transformation),
                    np.asarray(e.information),
                    bool(e.uncertain),
                )
                for e in self.graph.edges
            ],
            self.line_process_m,
            self.max_iterations,
        )

    @classmethod
    def from_snapshot(cls, snap: GraphSnapshot) -> PoseGraph:
        out = cls(snap.line_process_m, snap.max_iterations)
        reg = o3d.pipelines.registration
        for m in snap.poses:
            out.graph.nodes.append(reg.PoseGraphNode(m))
        for i, j, t, info, uncertain in snap.edges:
            out.graph.edges.append(reg.PoseGraphEdge(i, j, t, info, uncertain=uncertain))
            out.loop_edges += int(uncertain)
        return out

    def poses(self) -> list[Pose]:
        return [se2_from_matrix(np.asarray(n.pose)) for n in self.graph.nodes]

    def optimise(self) -> None:
        """Global optimisation (Levenberg-Marquardt with line process), node 0 fixed; the
        wall time goes to `optimise_ms`."""
        reg = o3d.pipelines.registration
        option = reg.GlobalOptimizationOption(
            max_correspondence_distance=self.line_process_m,
            edge_prune_threshold=0.25,
            preference_loop_closure=1.0,
            reference_node=0,
        )
        criteria = reg.GlobalOptimizationConvergenceCriteria()
        criteria.max_iteration = self.max_iterations
        t0 = time.perf_counter()
        reg.global_optimization(
            self.graph, reg.GlobalOptimizationLevenbergMarquardt(), criteria, option
        )
        self.optimise_ms.append((time.perf_counter() - t0) * 1e3)
        for n in self.graph.nodes:  # keep the nodes exactly planar between optimisations
            n.pose = se2_matrix(se2_from_matrix(np.asarray(n.pose)))

    def active_loops(self) -> int:
        """Loop edges the line process kept (confidence above the prune threshold)."""
        return sum(1 for e in self.graph.edges if e.uncertain and e.confidence > 0.25)


@dataclass
class GraphSnapshot:
    poses: np.ndarray  # n x 4 x 4, map frame
    edges: list[tuple[int, int, np.ndarray, np.ndarray, bool]]  # i, j, i in j, info, loop
    line_process_m: float
    max_iterations: int


def solve(snap: GraphSnapshot) -> tuple[list[Pose], float]:
    """The optimised poses of a snapshot and the optimisation's wall time (ms)."""
    g = PoseGraph.from_snapshot(snap)
    g.optimise()
    return g.poses(), g.optimise_ms[-1]


def relative(frame: Pose, pose: Pose) -> Pose:
    """`pose` in the frame of `frame` (frame^-1 . pose)."""
    c, s = math.cos(frame[2]), math.sin(frame[2])
    dx, dy = pose[0] - frame[0], pose[1] - frame[1]
    return (c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(pose[2] - frame[2])))


def compose(a: Pose, b: Pose) -> Pose:
    """a . b: pose b given in frame a, in a's parent frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], float(wrap_angle(a[2] + b[2])))


def angle_diff(a: float, b: float) -> float:
    return abs(math.remainder(a - b, math.tau))
