"""Geometry: cameras, the body model, kinematics, projection and the four limbs."""
