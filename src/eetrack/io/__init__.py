"""Reading and writing: sequence folders, calibrations, keypoint files, masks, safe writes."""
