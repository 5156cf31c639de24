"""Every diagnosis setting can be changed by name (``dr-bench diagnose --set``), checked, and the report lists
what was changed."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dr_bench.diagnosis import DiagnosisConfig, with_settings
from dr_bench.diagnosis.config import GROUPS, changed_settings, setting_names
from dr_bench.errors import SettingError


def test_every_field_of_every_group_has_a_name():
    config = DiagnosisConfig()
    top = [f.name for f in dataclasses.fields(config) if f.name not in GROUPS]
    grouped = [f"{g}.{f.name}" for g in GROUPS for f in dataclasses.fields(getattr(config, g))]
    assert setting_names() == top + grouped and len(set(setting_names())) == len(setting_names())


def test_settings_are_read_as_their_types_and_only_the_changed_ones_are_listed():
    config = with_settings({"z": "2.5", "multistep_steps": "4,8", "data.block_rows": "32",
                            "fit.interval_z": 2.576, "tail_cut": "inf", "threads": "none"})
    assert (config.z, config.multistep_steps, config.data.block_rows) == (2.5, (4, 8), 32)
    assert config.fit.interval_z == 2.576 and config.tail_cut == float("inf") and config.threads is None
    assert config.fit.gn_steps == DiagnosisConfig().fit.gn_steps  # the rest of the group as it was
    assert changed_settings(config) == {"z": 2.5, "multistep_steps": [4, 8], "tail_cut": float("inf"),
                                        "data.block_rows": 32, "fit.interval_z": 2.576}
    assert changed_settings(DiagnosisConfig()) == {} and changed_settings(with_settings({"threads": 4})) == {}


@pytest.mark.parametrize("settings, message", [
    ({"zz": 1}, "unknown diagnosis setting 'zz'"), ({"fit": 1}, "unknown diagnosis setting 'fit'"),
    ({"fit.z": 1}, "unknown diagnosis setting 'fit.z'"), ({"z": "x"}, "z must be a number"),
    ({"z": -1}, "z must be positive"), ({"z": "nan"}, "z must be a number"), ({"z": True}, "z must be a number"),
    ({"heldout_fraction": 1.5}, "heldout_fraction must be below 1"),
    ({"data.block_rows": 2.5}, "data.block_rows must be an integer"),
    ({"multistep_steps": "4,-1"}, "multistep_steps must be a comma-separated list of some positive numbers"),
])
def test_a_wrong_setting_is_refused_naming_it(settings, message):
    with pytest.raises(SettingError, match=message) as caught:
        with_settings(settings)
    assert caught.value.field == "settings"


@given(st.sampled_from(setting_names()), st.one_of(st.text(max_size=8), st.floats(), st.integers()))
def test_any_value_is_taken_or_refused_with_a_setting_error(name, value):
    try:
        config = with_settings({name: value})
    except SettingError:
        return
    assert isinstance(config, DiagnosisConfig)
