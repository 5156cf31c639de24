"""Domains of the Hopper: the table of named physical parameters (:mod:`~dr_bench.domain.parameters`), the
unmodelled effects built on them (:mod:`~dr_bench.domain.effects`) and domain randomization
(:mod:`~dr_bench.domain.randomization`)."""

from dr_bench.domain.parameters import (
    MASS_PARAMETERS,
    MAX_ACTION_DELAY,
    NOMINAL_GEAR,
    PARAMETERS,
    PRESETS,
    SOURCE,
    TARGET,
    DomainParameter,
    DomainParameters,
    load_domain_file,
    resolve_domain,
)

__all__ = ["MASS_PARAMETERS", "MAX_ACTION_DELAY", "NOMINAL_GEAR", "PARAMETERS", "PRESETS", "SOURCE", "TARGET",
           "DomainParameter", "DomainParameters", "load_domain_file", "resolve_domain"]
