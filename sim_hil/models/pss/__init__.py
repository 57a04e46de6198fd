"""Power system stabilizer models (IEEE Std 421.5)."""
