"""Transition data, in one place: the (state, action, next state) rows that collection writes and that the
diagnosis and calibration read.

- :mod:`~dr_bench.transitions.npz`: :class:`~dr_bench.transitions.npz.Transitions` (the checked arrays and
  their meta) and the kit's ``.npz`` files, with D4RL's key names;
- :mod:`~dr_bench.transitions.datasets`: Minari datasets, and :func:`~dr_bench.transitions.datasets.load_transitions`,
  which reads a file, a dataset folder or a dataset id;
- :mod:`~dr_bench.transitions.recordings`: the episodes of a Rerun recording as transitions (``dr-bench inspect
  --export``).

How a diagnosis cuts them into start states, targets and fit / held-out parts is the diagnosis' own
(:mod:`dr_bench.diagnosis.data`).
"""
