"""``panto run``'s engine: the HIL loop as OS processes, their signals and exit codes.

- ``config``: RunConfig, its checks and its sources (run config file, options, launch
  arguments);
- ``plan``: ``plan_run``, the node processes and their parameters (the launch file
  starts the same plan);
- ``processes``: the node processes (``Launcher``);
- ``domain``: one run per ROS domain (``claim_domain``);
- ``exits``: how a run ends (``Outcome``, the exit codes);
- ``outcome``: ``run`` and ``start``, the verdict and the exit code (``conclude``).

docs/run_engine.md tells the whole story.
"""
