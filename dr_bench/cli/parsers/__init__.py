"""Every command's parser: its options, choices, defaults and help, and where the function that runs it lives
(``run``, ``"module:function"``, which the dispatcher imports only when the command runs).

These modules load nothing heavy (no torch, engine, SciPy, Rerun or pandas), so that ``dr-bench --help`` and
every ``dr-bench CMD --help`` answer at once; the names and defaults they show come from
:mod:`dr_bench.names` and :mod:`dr_bench.experiment_fields`, which the implementations use too.
"""
