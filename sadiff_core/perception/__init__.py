"""Perception: boxes, masks from depth, keypoints, tracking, grounding, observation files, drawing."""
