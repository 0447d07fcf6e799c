"""The simulator node's own clock: still until start(), frozen by stop(), started once."""

from __future__ import annotations

import time

from conftest import spin_until


def test_the_world_runs_from_start_to_stop_only(ros_context, executor):
    from vineyard_nav.sim.node import SimulatorNode

    simulator = SimulatorNode(context=ros_context, start=False)
    executor.add_node(simulator)
    time.sleep(0.3)
    assert simulator.run_time() == 0.0 and simulator.frames_published == 0
    simulator.start()
    assert spin_until(executor, lambda: simulator.frames_published >= 3, timeout=20.0)
    simulator.stop()
    frames, run_time = simulator.frames_published, simulator.run_time()
    time.sleep(0.3)
    assert simulator.frames_published == frames and simulator.run_time() == run_time
    assert 0.0 < run_time < 20.0
    simulator.start()  # a second start is a no-op, not a restart of finished threads
    time.sleep(0.2)
    assert simulator.frames_published == frames
