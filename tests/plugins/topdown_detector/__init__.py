"""A third-party detector: vertical grasps at seeded samples of the highest points of the depth image."""

import numpy as np

from grare_sim.types import GraspCandidates


class TopDownDetector:
    name = "topdown"

    def __init__(self, seed=0, max_candidates=50, width=0.06):
        self.seed = seed
        self.max_candidates = max_candidates
        self.width = width

    def detect(self, frame):
        depth = np.asarray(frame.depth, dtype=np.float64)
        v, u = np.nonzero(depth > 0)
        z = depth[v, u]
        K = frame.intrinsics
        pts = np.stack([(u + 0.5 - K[0, 2]) * z / K[0, 0], (v + 0.5 - K[1, 2]) * z / K[1, 1], z], axis=1)
        R_wc = frame.T_world_cam[:3, :3]
        up = (pts @ R_wc.T)[:, 2] + frame.T_world_cam[2, 3]  # world height of each point
        top = np.argsort(-up)[: max(1, len(up) // 10)]  # the highest tenth: object tops, not the bin floor
        rng = np.random.default_rng(self.seed)
        pick = rng.choice(top, size=min(self.max_candidates, len(top)), replace=False)
        rots = []
        for yaw in rng.uniform(-np.pi, np.pi, len(pick)):
            approach = np.array([0.0, 0.0, -1.0])  # world: straight down
            closing = np.array([np.cos(yaw), np.sin(yaw), 0.0])
            R_wg = np.stack([approach, closing, np.cross(approach, closing)], axis=1)
            rots.append(R_wc.T @ R_wg)  # camera frame
        k = len(pick)
        return GraspCandidates(rotations=np.array(rots).reshape(k, 3, 3), translations=pts[pick],
                               widths=np.full(k, self.width), heights=np.full(k, 0.02), depths=np.full(k, 0.02),
                               scores=up[pick])
