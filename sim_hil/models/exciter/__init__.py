"""Excitation system models (IEEE Std 421.5)."""
