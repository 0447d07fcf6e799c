"""`vineyard-nav bench`: speed of the row fitting (bench_perception), of the NMPC (bench_nmpc)
and of offline replay (bench_replay), each measured in the same run as the baseline or target
it is compared with; command.py runs them and prints or dumps the results."""
