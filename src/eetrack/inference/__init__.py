"""Inference: particle filters, the pose tracker, the limb filters and eq. (5)."""
