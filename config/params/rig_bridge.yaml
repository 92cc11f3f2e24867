# ROS parameters of rig_bridge (ros2 run panto_ros rig_bridge --ros-args
# --params-file config/params/rig_bridge.yaml). Ranges and meanings:
# `ros2 param describe /rig_bridge <name>`. The envelope is not here: it comes from the
# rig config and appears as read-only limits.* parameters.
rig_bridge:
  ros__parameters:
    mode: realtime              # realtime | lockstep (read-only)
    rig: virtual                # config/rigs/<name>.yaml or a path (read-only)
    rate_hz: 1000.0             # equal to the catenary's
    predictor: ''               # '' (the rig config's) | none | taylor | line | model
    catenary: ''                # the catenary node's config (line and model predictors)
    line_overrides: ['']        # the catenary node's line_overrides (the same line)
    deviation: ''               # the catenary node's deviation (the same line as built)
    seed: -1                    # the catenary node's seed (-1: the deviation file's)
    pantograph: ''              # model predictor: the pantograph on the rig (config or
                                # identified model)
    contact_stiffness: 50000.0  # model predictor: contact stiffness of that model (N/m)
    speed_kmh: 0.0              # the catenary node's speed (line and model predictors)
    start_position: 0.0         # the catenary node's start position (m)
    duration_s: 0.0             # closed-loop seconds, then ramp out; 0: until deactivated
    autostart: false            # true: configure and activate by itself (panto run)
    exit_on_trip: false         # true: exit 3 once parked after a trip
    exit_when_parked: false     # true: exit 0 once parked after duration_s
    wait_for: ['contact_force>=1']  # autostart configures and activates once these hold
    lockstep_timeout_s: 5.0     # lockstep: the rig's answer overdue by this is stale
    joint: wire_segment         # the actuator's joint in rig/actuator/state
    diagnostics_period_s: 1.0
    report_path: ''
    frame_id: panhead
    task: loop                  # loop | frf (the pantograph's stepped sine, no catenary)
    frf_path: ''                # frf: measurement written at exit (complete, parked)
    frf_z0: 0.0                 # frf: static contact height of the segment (m)
    frf_fmin: 0.3               # frf: lowest frequency (Hz)
    frf_fmax: 20.0              # frf: highest frequency (Hz)
    frf_points: 15              # frf: log-spaced frequencies
    frf_max_amplitude: 0.02     # frf: largest segment amplitude (m)
    frf_force_share: 0.25       # frf: largest force amplitude / static force
