"""Geometry below everything else: point-cloud operations (numpy + scipy), see :mod:`.pointcloud`."""

from grare_sim.geometry.pointcloud import (back_project_pixel, fps_batched, pca_normals, project_points,
                                           ransac_plane, vote_object_ids, voxel_centroids, voxel_grid,
                                           workspace_mask)

__all__ = ["voxel_grid", "voxel_centroids", "fps_batched", "project_points", "back_project_pixel",
           "pca_normals", "ransac_plane", "workspace_mask", "vote_object_ids"]
