"""Whole runs: one sequence (:mod:`~eetrack.pipeline.run`), many (:mod:`.batch`)."""
