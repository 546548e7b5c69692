"""Gesture perception: camera sources, the synthetic camera, calibration and classification."""
