"""Reporting: errors, the output folder, figures, overlays and the HumanEva benchmark."""
