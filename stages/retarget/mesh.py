"""The interaction mesh: a Delaunay tetrahedralisation of the source points (object keypoints +
human keypoints) and its uniform-weight graph Laplacian L, L_i(P) = p_i - mean of p_i's neighbours."""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay, QhullError


def delaunay(points: np.ndarray) -> Delaunay:
    """Delaunay tetrahedralisation of (N, 3) points; degenerate (near-coplanar) inputs are retried
    with joggled input (qhull ``QJ``)."""
    try:
        return Delaunay(points)
    except QhullError:
        return Delaunay(points, qhull_options="QJ Qbb Qc")


def delaunay_edges(points: np.ndarray) -> np.ndarray:
    """(E, 2) unique undirected edges (i < j) of the Delaunay tetrahedralisation."""
    indptr, indices = delaunay(points).vertex_neighbor_vertices
    i = np.repeat(np.arange(len(points)), np.diff(indptr))
    keep = i < indices
    return np.stack([i[keep], indices[keep]], axis=1)


def neighbor_laplacian(points: np.ndarray) -> np.ndarray:
    """(N, N) uniform Laplacian of the Delaunay graph of ``points``, built from qhull's
    vertex-neighbour lists."""
    n = len(points)
    indptr, indices = delaunay(points).vertex_neighbor_vertices
    deg = np.diff(indptr)
    rows = np.repeat(np.arange(n), deg)
    L = np.zeros((n, n))
    L[rows, indices] = -1.0 / np.repeat(np.maximum(deg, 1), deg)
    L[np.arange(n), np.arange(n)] = (deg > 0).astype(float)
    return L


def laplacian_matrix(n: int, edges: np.ndarray) -> np.ndarray:
    """(n, n) dense uniform Laplacian: L = I - D^-1 A (rows of isolated vertices are zero)."""
    A = np.zeros((n, n))
    A[edges[:, 0], edges[:, 1]] = 1.0
    A[edges[:, 1], edges[:, 0]] = 1.0
    deg = A.sum(1)
    L = -A / np.maximum(deg, 1.0)[:, None]
    L[np.arange(n), np.arange(n)] = (deg > 0).astype(float)
    return L


class InteractionMesh:
    """One frame's mesh: ``source`` (N, 3) = [object keypoints (M); human keypoints (K)], the
    topology from their Delaunay tetrahedralisation, and the source Laplacian coordinates."""

    def __init__(self, object_points: np.ndarray, human_points: np.ndarray):
        self.object_points = np.asarray(object_points, float)
        self.source = np.concatenate([self.object_points, np.asarray(human_points, float)])
        self.num_object = len(self.object_points)
        self.L = neighbor_laplacian(self.source)
        self.L_source = self.L @ self.source
        # columns of L acting on the robot points (the object points are constants of q)
        self.L_robot = np.ascontiguousarray(self.L[:, self.num_object:])
        self.L_object_term = self.L[:, :self.num_object] @ self.object_points

    @property
    def edges(self) -> np.ndarray:
        """(E, 2) edges i < j of the mesh (from L's off-diagonal pattern)."""
        i, j = np.nonzero(np.triu(self.L != 0, 1) | np.triu(self.L.T != 0, 1))
        return np.stack([i, j], axis=1)

    def target(self, robot_points: np.ndarray) -> np.ndarray:
        return np.concatenate([self.object_points, robot_points])

    def residual(self, robot_points: np.ndarray) -> np.ndarray:
        """(N, 3) L_i(target) - L_i(source)."""
        return self.L_object_term + self.L_robot @ robot_points - self.L_source

    def residual_jacobian(self, robot_jacobians: np.ndarray) -> np.ndarray:
        """(N, 3, n) d residual / dq from the robot keypoint Jacobians (K, 3, n)."""
        K, _, n = robot_jacobians.shape
        return (self.L_robot @ robot_jacobians.reshape(K, 3 * n)).reshape(-1, 3, n)
