"""Plant models, one module per model."""
