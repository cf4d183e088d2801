"""Calibration files: Cityscapes camera JSON (native), KITTI calib text, OpenCV YAML, COLMAP cameras.txt."""
