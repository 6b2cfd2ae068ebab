"""Synthetic subjects and trials with ground truth, generated from the hand model itself."""
