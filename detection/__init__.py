"""Bone collision detection from the slope ratio of the force curve."""
