"""Making calibrations: cameras from a calibration board, the shared bundle adjustment.

:mod:`~eetrack.calibration.bundle` refines cameras, free points and rigid object poses together
(SciPy ``least_squares``, sparse Jacobian, robust loss); the board calibration builds on it.
"""
