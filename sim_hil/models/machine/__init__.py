"""Synchronous machine models."""
