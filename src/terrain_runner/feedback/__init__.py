"""Reduced-order linear feedback around a tracked reference (paper §3, second half)."""
