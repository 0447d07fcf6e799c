"""`vineyard-nav bench`: speed of the row fitting (bench_perception) and of the NMPC
(bench_nmpc), each measured in the same run as the baseline it is compared with; command.py
runs them and prints or dumps the results."""
