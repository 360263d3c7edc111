"""cdpr_calib: camera and rig model, calibration targets, detection, bundle adjustment, exports."""
