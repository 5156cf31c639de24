"""Policies run in the engines: collection of transitions, evaluation, the replay of recorded states,
sensor noise and video (the transitions' formats are :mod:`dr_bench.transitions`)."""
