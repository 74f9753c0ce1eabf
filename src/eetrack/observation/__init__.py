"""Observation models: features, eq. (4), silhouette, eq. (3), eigen-templates, eqs. (10)-(11)."""
