"""Hardware-in-the-loop: the real-time plant process and the `pss hil` orchestration."""
