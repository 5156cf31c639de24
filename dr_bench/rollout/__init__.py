"""Policies run in the engines, and the data they make: collection, evaluation, the replay of recorded
states, transitions files (npz and Minari), sensor noise and video."""
