"""The jobs around the nodes, one folder per job, behind the `vineyard-nav` command.

bags/ reads, writes and records ROS 2 bags; replay/ is `vineyard-nav replay`; evaluation/ runs
closed loops against the simulator and scores them (`vineyard-nav eval`); benchmarks/ times
the core against its baselines (`vineyard-nav bench`). bringup.py starts the node graph
(`vineyard-nav bringup`), demo.py is `vineyard-nav demo`, and stop_signals.py makes Ctrl-C
and SIGTERM stop every command cleanly.
"""
