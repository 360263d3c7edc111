"""cdpr_perception: platform pose (multi-camera PnP + GTSAM) and cable tangents (stereo)."""
