"""Synthetic test sequences: an ellipsoid body (not the tracker's cones) in a textured room."""
