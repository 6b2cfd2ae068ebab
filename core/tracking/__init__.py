"""Tracking: the paper's cascaded EKF, a full EKF, an RTS smoother and a frame-wise baseline."""
