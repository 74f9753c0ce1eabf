"""Reading and writing: sequence folders, calibrations, configuration, models, mocap, HumanEva."""
