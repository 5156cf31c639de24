"""Speed and memory measurements, every one behind one interleaved-rounds timer (:mod:`dr_bench.perf.timer`).

The machine is shared and noisy: candidates run in rounds (each round runs every candidate once, in
the same order), and the figures that count are ratios of medians from the same run.
"""
