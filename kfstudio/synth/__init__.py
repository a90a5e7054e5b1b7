"""Synthetic shapes and sequences with exact ground truth."""
