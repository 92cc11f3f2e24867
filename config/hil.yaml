# The default HIL run: `panto run` with no arguments uses this file.
# Any key can be given on the command line too (see `panto run --help`); the command
# line wins. Node parameters not listed here come from config/params/<node>.yaml.
pantograph: en50318_reference   # config/pantographs/<name>.yaml, or a path
catenary: simple                # config/catenaries/<name>.yaml, or a path
deviation: null                 # config/deviations/<name>.yaml or a path: the FE line
                                # as built (docs/lines.md, "Geometry deviation")
seed: null                      # seed of the deviation (null: the file's seed:)
speed_kmh: 250.0                # train speed
mode: realtime                  # realtime | lockstep
rate_hz: 1000.0                 # loop rate of pantograph_sim and catenary
substeps: 4                     # Runge-Kutta sub-steps per tick (non-linear models)
duration: null                  # simulated seconds; null: the rest of the line
start_position: 0.0             # m along the line at t0
limit_profile: en50367          # en50367 | monorail (the monitor's limit checks)
watchdog_s: 0.05                # realtime: wire state older than this is stale
watchdog_action: zero_command   # hold | zero_command
realtime_priority: 10           # realtime: SCHED_FIFO of pantograph_sim and catenary (all
                                # their threads; the tick thread one above; monitor and
                                # recorder at half of it)
                                # (0: normal scheduling; refused with a warning if not allowed)
record: true                    # start the recorder (bag folder: --bag)
pantographs: 1                  # on the line; above 1 each pantograph has its own
                                # pantograph_sim and quality_monitor (pantograph_i/...)
spacing: 200.0                  # m between consecutive pantographs
network: false                  # false: DDS discovery on this host only; true: the
                                # environment decides (README: "Network safety")
