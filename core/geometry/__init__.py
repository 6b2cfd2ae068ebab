"""Marker geometry shared by calibration and tracking: rigid fits, root frames, the hand check."""
