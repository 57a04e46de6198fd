"""External network models."""
