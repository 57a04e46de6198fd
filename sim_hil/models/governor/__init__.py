"""Speed governor models."""
