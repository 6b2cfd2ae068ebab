"""Subject entry validation and model calibration."""
