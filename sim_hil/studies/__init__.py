"""Offline (lock-step, faster than real time) studies."""
