# Board configuration for generator unit 1 (read by: pss controller --config FILE).
# install.sh writes /etc/pss/unit-N.yaml from this file once (never overwrites it); review
# it before enabling the unit (docs/install.md).
bus:
  interface: socketcan
  channel: can0
  bitrate: 500000
unit: 1
rate_hz: 20
max_missing: 3
recovery_frames: 10
overrun_degrade_count: 3
# Loop delay from the AVR's echo of the command counter (pss.dbc 1.1, PSS_INPUT CmdEcho):
# beyond one period for 3 cycles → FAILSAFE (Vs 0). `action: cpss` keeps the CPSS instead,
# which measured worse than no PSS with 2 or more periods of delay (issue 11 note).
loop_delay:
  max_round_trip_periods: 1
  action: zero
stall_periods: 3             # a cycle more than 3 periods late: backlog discarded
resume_samples: 5            # then DEGRADED (CPSS) until 5 clean samples
foreign_sender_hold_s: 2.0   # another sender's AVR_PSS_CMD for this unit: FAILSAFE
snapshot:
  path: /var/lib/pss/identifier-unit-1.json
  period_s: 60
# First boot: OFF (Vs 0) until an operator enables APSS with `pss mode`; the mode, who set
# it, when and why are kept in this file across restarts. `initial: cpss` starts with the
# conventional PSS instead.
operating_mode:
  path: /var/lib/pss/mode-unit-1.json
  initial: "off"
realtime:
  sched_fifo_priority: 80
  cpu_affinity: [1]
  mlockall: true
  gc_freeze: true
  # idle_latency_us: pss-cpu-idle.service keeps the CPU out of deep idle states (needs root)
controller:
  input_signal: speed
  u_max: 0.1
  u_min: -0.1
  rate_limit: 2.0
  warmup_output: cpss
