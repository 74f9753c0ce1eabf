"""Exports of a tracked output folder: TRC, CSV, C3D, skeleton BVH, overlay video, 3D viewer."""
