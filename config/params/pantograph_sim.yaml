# ROS parameters of pantograph_sim (ros2 run panto_ros pantograph_sim --ros-args
# --params-file config/params/pantograph_sim.yaml). Ranges and meanings:
# `ros2 param describe /pantograph_sim <name>`.
pantograph_sim:
  ros__parameters:
    mode: realtime                  # realtime | lockstep (read-only)
    pantograph: en50318_reference   # model config: shipped name or path (read-only)
    rate_hz: 1000.0                 # tick rate; equal to the catenary's
    substeps: 4
    exact: true                     # exact tick for linear models
    speed_kmh: 0.0                  # train speed for aerodynamic loads (0: model default)
    contact_stiffness: 50000.0      # N/m, EN 50318
    contact_damping: 0.0
    duration_s: 0.0                 # 0: run until stopped
    watchdog_s: 0.05
    watchdog_action: zero_command   # hold | zero_command
    command_limit: 1000.0           # N, larger |actuator/command| is refused
    wait_for: ['contact_force>=1']  # start once the catenary (or a rig) listens
    retry_s: 0.5                    # re-send an unanswered step after (s, wall)
    handshake_retry_s: 5.0          # re-send the unanswered t0 sample after (s, wall)
    start_timeout_s: 0.0            # 0: wait for ever
    max_lag_ticks: 100
    realtime_priority: 0            # SCHED_FIFO priority of the tick thread (0: off)
    spin_us: 150.0                  # realtime: sleep to this before a deadline, then spin
    lock_memory: true               # realtime: mlockall when allowed
    diagnostics_period_s: 1.0
    report_path: ''
    frame_id: panhead
    publish_clock: true             # lockstep: /clock (one of several pantographs does)
