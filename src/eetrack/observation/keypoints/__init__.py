"""2D keypoints: the detector, the subject in every view, triangulation and the keypoint term."""
