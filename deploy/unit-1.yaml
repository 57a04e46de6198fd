# Board configuration for generator unit 1 (read by: pss controller --config FILE).
bus:
  interface: socketcan
  channel: can0
unit: 1
rate_hz: 20
max_missing: 3
recovery_frames: 10
overrun_degrade_count: 3
snapshot:
  path: /var/lib/pss/identifier-unit-1.json
  period_s: 60
realtime:
  sched_fifo_priority: 80
  cpu_affinity: [1]
  mlockall: true
  gc_freeze: true
  # idle_latency_us: the unit file keeps CPU 1 out of deep idle states (needs root, so there)
controller:
  input_signal: speed
  u_max: 0.1
  u_min: -0.1
  rate_limit: 2.0
  warmup_output: cpss
  mode: apss
