"""Closed-loop evaluation against the built-in simulator, as the paper's Table I measures it:
one live run through the real node graph (closed_loop) or one in simulated lock-step without
DDS (lockstep), the scenario suite and fault table over seeds (evaluate, faults, soak), and
what scores and shows a run (ground_truth, monitor, table, plots)."""
