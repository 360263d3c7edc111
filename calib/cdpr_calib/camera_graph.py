"""Initial extrinsics from the camera graph.

Nodes are the cameras and the bodies (the base with its fixed surveyed boards, and every moving
board or platform pose of a frame); an edge is a PnP pose ``T_cam_body`` of a body seen by a
camera. Starting from the base, cameras and bodies are located breadth first: a camera from
every already located body it sees, a body from every already located camera that sees it, the
candidate poses being averaged (rotation mean and weighted mean of translations) where several
paths (cycles) exist. Two sweeps over all edges then re-average every node from all its
neighbours. A camera the graph cannot reach from the base is an error that names it.

Without a surveyed board (relative mode) the chaining starts from a reference camera instead,
which is the origin; fixed boards surveyed with an uncertainty start it at their surveyed poses
(``seeds``).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .ba_problem import ObservationGroup
from .intrinsics_init import solve_pnp
from .observations import BASE_BODY, BoardDetection, BodyKey, FloatArray, TargetLayout


class CameraGraphError(ValueError):
    """The camera graph does not connect every camera to the base frame."""

    def __init__(self, message: str, cameras: list[str]) -> None:
        super().__init__(message)
        self.cameras = cameras


@dataclass
class PnPEdge:
    """A PnP pose of one body seen by one camera (merged over the body's boards)."""

    camera: str
    body: BodyKey
    T_cam_body: FloatArray
    n_points: int
    rms_px: float
    ambiguity: float

    @property
    def weight(self) -> float:
        return float(self.n_points) * max(1.0 - self.ambiguity, 0.05) / (1.0 + self.rms_px)


def build_groups(detections: list[BoardDetection], layout: TargetLayout) -> list[ObservationGroup]:
    """One observation group per detection, corners expressed in their body's frame."""
    groups = []
    for d in detections:
        body, p_body = layout.points_body(d)
        groups.append(
            ObservationGroup(
                camera=d.camera,
                body=body,
                frame_id=d.frame_id,
                board=d.board,
                corner_ids=np.asarray(d.corner_ids, dtype=np.int64),
                p_body=p_body,
                pixels=np.asarray(d.pixels, dtype=float),
                n_views=d.n_views,
            )
        )
    return groups


def pnp_edges(
    groups: list[ObservationGroup], intrinsics: dict[str, FloatArray], max_rms_px: float = 5.0
) -> list[PnPEdge]:
    """PnP of every (camera, body) pair, merging the body's boards (and, for the static base,
    all frames)."""
    merged: dict[tuple[str, BodyKey], list[ObservationGroup]] = defaultdict(list)
    for g in groups:
        merged[(g.camera, g.body)].append(g)
    edges = []
    for (cam, body), gs in merged.items():
        p = np.concatenate([g.p_body for g in gs])
        uv = np.concatenate([g.pixels for g in gs])
        res = solve_pnp(p, uv, intrinsics[cam])
        if res is None:
            continue
        T, rms, amb = res
        if rms > max_rms_px:
            continue
        edges.append(PnPEdge(cam, body, T, len(p), rms, amb))
    return edges


def average_poses(poses: list[FloatArray], weights: list[float]) -> FloatArray:
    """Weighted average of 4x4 poses: rotation mean (scipy) and weighted translation mean."""
    w = np.asarray(weights, dtype=float)
    w = w / w.sum()
    Rs = Rotation.from_matrix(np.stack([P[:3, :3] for P in poses]))
    T = np.eye(4)
    T[:3, :3] = Rs.mean(weights=w).as_matrix()
    T[:3, 3] = np.sum(w[:, None] * np.stack([P[:3, 3] for P in poses]), axis=0)
    return T


def initialise_extrinsics(
    cameras: list[str],
    edges: list[PnPEdge],
    refine_sweeps: int = 2,
    *,
    reference: str | None = None,
    seeds: dict[BodyKey, FloatArray] | None = None,
) -> tuple[dict[str, FloatArray], dict[BodyKey, FloatArray], list[BodyKey]]:
    """Locate cameras and bodies in the base frame by chaining PnP poses from the base.

    Parameters
    ----------
    cameras : list[str]
    edges : list[PnPEdge]
    refine_sweeps : int
        Re-averaging sweeps after every node is located.
    reference : str, optional
        Relative mode: this camera is the origin (``T_base_cam = I``, the "base" frame is its
        frame) and the chaining starts from it instead of the fixed boards.
    seeds : dict[body, (4, 4)], optional
        Bodies located beforehand (surveyed boards at their surveyed ``T_base_body``); they
        start the chaining with the base and keep these poses. Returned with the others.

    Returns
    -------
    T_base_cam : dict[str, (4, 4)]
    T_base_body : dict[body, (4, 4)]
        Moving bodies reached from the base (the base itself is not included).
    unreached_bodies : list[body]
        Bodies not connected to the base (their observations cannot be used).

    Raises
    ------
    CameraGraphError
        Some cameras are not connected to the base; the message names them.
    """
    by_cam: dict[str, list[PnPEdge]] = defaultdict(list)
    by_body: dict[BodyKey, list[PnPEdge]] = defaultdict(list)
    for e in edges:
        by_cam[e.camera].append(e)
        by_body[e.body].append(e)
    T_base_cam: dict[str, FloatArray] = {}
    T_base_body: dict[BodyKey, FloatArray] = {BASE_BODY: np.eye(4)}
    if reference is not None:
        T_base_cam[reference] = np.eye(4)
        del T_base_body[BASE_BODY]
    fixed_nodes = set(seeds or {}) | {BASE_BODY}
    T_base_body.update({b: np.asarray(T, float).copy() for b, T in (seeds or {}).items()})

    def locate_camera(cam: str) -> FloatArray | None:
        cand = [
            (T_base_body[e.body] @ np.linalg.inv(e.T_cam_body), e.weight)
            for e in by_cam[cam]
            if e.body in T_base_body
        ]
        if not cand:
            return None
        return average_poses([c[0] for c in cand], [c[1] for c in cand])

    def locate_body(body: BodyKey) -> FloatArray | None:
        cand = [
            (T_base_cam[e.camera] @ e.T_cam_body, e.weight)
            for e in by_body[body]
            if e.camera in T_base_cam
        ]
        if not cand:
            return None
        return average_poses([c[0] for c in cand], [c[1] for c in cand])

    while True:
        new_cams = {
            c: T for c in cameras if c not in T_base_cam if (T := locate_camera(c)) is not None
        }
        T_base_cam.update(new_cams)
        new_bodies = {
            b: T for b in by_body if b not in T_base_body if (T := locate_body(b)) is not None
        }
        T_base_body.update(new_bodies)
        if not new_cams and not new_bodies:
            break
    cut = [c for c in cameras if c not in T_base_cam]
    if cut:
        no_views = [c for c in cut if not by_cam[c]]
        msg = (
            f"the camera graph does not connect {', '.join(cut)} to the base frame: no chain of "
            "boards seen in the same frame leads from these cameras to a fixed surveyed board"
        ) if reference is None else (
            f"the camera graph does not connect {', '.join(cut)} to the reference camera "
            f"{reference}: no chain of boards seen in the same frame leads from these cameras "
            f"to it (connected: {', '.join(sorted(T_base_cam))})"
        )
        if no_views:
            msg += f" ({', '.join(no_views)}: no usable board view at all)"
        raise CameraGraphError(msg, cut)
    for _ in range(refine_sweeps):
        for b in list(T_base_body):
            if b not in fixed_nodes:
                T = locate_body(b)
                if T is not None:
                    T_base_body[b] = T
        for c in cameras:
            T = locate_camera(c)
            if T is not None and c != reference:
                T_base_cam[c] = T
    unreached = [b for b in by_body if b not in T_base_body]
    T_base_body.pop(BASE_BODY, None)
    return T_base_cam, T_base_body, unreached


def bodies_from_cameras(
    T_base_cam: dict[str, FloatArray], edges: list[PnPEdge]
) -> dict[BodyKey, FloatArray]:
    """Poses of the moving bodies from given camera poses (average over the cameras that see
    each body), e.g. when the extrinsics come from an initial guess file."""
    cand: dict[BodyKey, list[tuple[FloatArray, float]]] = defaultdict(list)
    for e in edges:
        if e.body != BASE_BODY and e.camera in T_base_cam:
            cand[e.body].append((T_base_cam[e.camera] @ e.T_cam_body, e.weight))
    return {b: average_poses([c[0] for c in cs], [c[1] for c in cs]) for b, cs in cand.items()}
