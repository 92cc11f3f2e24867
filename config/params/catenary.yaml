# ROS parameters of the catenary node.
catenary:
  ros__parameters:
    mode: realtime          # realtime | lockstep, as pantograph_sim (read-only)
    catenary: simple        # model config: shipped name or path (read-only)
    line_overrides: ['']    # e.g. ['line.repeat=true'] for the spans repeated without end
    deviation: ''           # geometry deviation (config/deviations name or path; FE line)
    seed: -1                # seed of the deviation's random parts; -1: the file's seed:
    speed_kmh: 250.0
    start_position: 0.0     # m along the line at t0 (pantograph 1)
    pantographs: 1          # above 1: pantograph_i/... topics, one contact point each
    spacing: 200.0          # m from each pantograph to the next one behind it
    rate_hz: 1000.0         # equal to pantograph_sim's
    speed_ramp_m: 0.0       # m to reach speed_kmh from rest (a rig's ramp-in); 0: at speed
    wait_for: ['']          # e.g. ['train/odometry>=2'] to wait for monitor and recorder
    realtime_priority: 0    # SCHED_FIFO priority (0: off)
    diagnostics_period_s: 1.0
    frame_id: track
    report_path: ''         # line report (JSON) at exit; empty: none
