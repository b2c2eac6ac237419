"""Geometry below everything else (numpy + scipy): point-cloud operations (:mod:`.pointcloud`) and the
support of a bin scene (:mod:`.support`)."""

from grare_sim.geometry.pointcloud import (back_project_pixel, fps_batched, pca_normals, project_points,
                                           ransac_plane, unit, vote_object_ids, voxel_centroids,
                                           voxel_down_sample_open3d, voxel_grid, workspace_mask)
from grare_sim.geometry.support import split_support

__all__ = ["voxel_grid", "voxel_centroids", "voxel_down_sample_open3d", "fps_batched", "project_points",
           "back_project_pixel", "unit", "pca_normals", "ransac_plane", "workspace_mask", "vote_object_ids",
           "split_support"]
