# ROS parameters of virtual_rig (ros2 run panto_ros virtual_rig --ros-args
# --params-file config/params/virtual_rig.yaml).
virtual_rig:
  ros__parameters:
    mode: realtime              # realtime (own 1 kHz clock) | lockstep (one step per command)
    rig: virtual                # config/rigs/<name>.yaml or a path
    pantograph: en50318_reference
    speed_kmh: 0.0              # for speed-dependent pantograph loads (0: model default)
    rate_hz: 1000.0
    substeps: 4                 # actuator, pantograph and load cell sub-steps per sample
    seed: 0                     # load-cell noise
    contact_stiffness: 50000.0  # N/m, panhead on segment and on its stop
    gravity: true               # the segment's weight on the load cell
    joint: wire_segment
    realtime_priority: 0
    max_lag_ticks: 5            # realtime: a longer backlog is dropped (the rig's time pauses)
    time_runs_on: false         # realtime: true: the rig's time runs on while the process is
                                # not scheduled (missed ticks integrated, newest published)
    fault: ''                   # '' none | load_cell_stale | nan_force | stuck | sign_flip |
                                # state_dropped | offset_drift | burst | stall
    fault_at_s: 0.0             # s of rig time, from fault_from, to the fault's onset
    fault_from: start           # start (the rig's start) | contact (first panhead contact)
    fault_value: 0.0            # offset_drift: N/s; burst, stall: s
    # The wrong rig (issue 22): the simulated pantograph's top (head) and lowest (frame)
    # stage scaled, and the actuator and segment instead of the rig config's (-1: its).
    head_mass_factor: 1.0
    head_stiffness_factor: 1.0
    head_damping_factor: 1.0
    frame_mass_factor: 1.0
    frame_stiffness_factor: 1.0
    frame_damping_factor: 1.0
    actuator_delay_s: -1.0      # s
    actuator_natural_hz: -1.0   # Hz
    actuator_damping: -1.0
    segment_mass_kg: -1.0       # kg
    publish_truth: true         # rig/truth: true segment z, v, contact force (effort)
    report_path: ''             # JSON at exit: the truth and the fault as played
    run_id: ''
    diagnostics_period_s: 1.0
    frame_id: rig_load_cell
