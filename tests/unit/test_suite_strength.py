"""The suite's drawing by signal strength and its tables against an oracle's power."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dr_bench.diagnosis.power import oracle_power, report_alpha
from dr_bench.diagnosis.suite.cases import DETECTABLE_LAMBDA, make_case, make_case_by_size, score_case
from dr_bench.diagnosis.suite.power_tables import (baseline_comparison, baseline_markdown, beside_markdown,
                                                   oracle_lambda, power_figure, power_markdown, power_summary, wilson)
from dr_bench.diagnosis.suite.strength import (BOUND_MARGIN, FIXED_SIZE, LAMBDA_RANGE, MAX_FACTOR, _from_offset,
                                               draw_targets, sizing_range)
from dr_bench.domain.effects import EFFECTS
from dr_bench.domain.parameters import TARGET


@given(st.integers(0, 10_000))
def test_targets_put_the_weakest_effect_log_uniform_and_the_others_above_it(seed):
    names = ["torso_mass", "joint_damping", "action_delay", "observation_noise", "joint_armature"]
    targets = draw_targets(names, np.random.default_rng(seed))
    assert set(targets) == {"torso_mass", "joint_damping", "joint_armature"}  # a delay and the noise keep their size
    weakest = min(targets.values())
    assert LAMBDA_RANGE[0] <= weakest <= LAMBDA_RANGE[1]
    assert all(weakest <= t <= LAMBDA_RANGE[1] for t in targets.values())
    assert draw_targets(["action_delay"], np.random.default_rng(seed)) == {}


def test_the_weakest_target_spans_the_range_log_uniformly():
    weakest = [min(draw_targets(["torso_mass"], np.random.default_rng(s)).values()) for s in range(2000)]
    logs = np.log10(weakest)
    # log-uniform over 0..4: a quarter of the draws per decade
    counts = np.histogram(logs, bins=[0, 1, 2, 3, 4])[0]
    assert np.all(np.abs(counts / 2000 - 0.25) < 0.04)


@given(st.sampled_from([n for n in EFFECTS if n not in FIXED_SIZE]), st.floats(-50, 50))
def test_a_resized_effect_stays_within_its_bounds_less_the_margin_and_the_factor(name, offset):
    nominal = EFFECTS[name].value_in(TARGET)
    value = _from_offset(name, offset, nominal)
    low, high = EFFECTS[name].bounds
    inner_low, inner_high = sizing_range(name)
    assert low < inner_low <= value <= inner_high < high
    # the margin is BOUND_MARGIN of the way from the nominal to each bound, in the fit's coordinate
    u = math.log if name.endswith("_mass") or name in ("actuator_gain", "ground_friction") else (lambda x: x)
    for end, inner in ((low, inner_low), (high, inner_high)):
        assert u(end) - u(inner) == pytest.approx(BOUND_MARGIN * (u(end) - u(nominal)))
    if name.endswith("_mass") or name in ("actuator_gain", "ground_friction"):
        assert nominal / MAX_FACTOR - 1e-9 <= value <= nominal * MAX_FACTOR + 1e-9


def test_strength_cases_cover_both_engines_and_size_drawn_ones_are_the_suites_before():
    cases = [make_case(i, 1) for i in range(200)]
    share = sum(c.backend == "pybullet" for c in cases) / len(cases)
    assert 0.4 < share < 0.6
    assert all(not c.near_limit for c in cases)
    assert all(set(c.target_lambdas) == {n for n in c.effects if n not in FIXED_SIZE} for c in cases)
    old = make_case_by_size(10, 0)  # the size-drawn suite seed 0's case 10, which tests are built on
    assert set(old.effects) == {"torso_mass", "thigh_mass"} and old.noise == 0.05 and old.target_lambdas == {}
    assert make_case(10, 0, "size") == old
    with pytest.raises(ValueError, match="unknown drawing 'sizes'; valid: strength, size"):
        make_case(0, 1, "sizes")


def test_a_withheld_effect_too_weak_to_show_or_a_stand_in_too_close_to_refuse_is_scored_apart():
    withheld = next(c for c in (make_case(i, 1) for i in range(40)) if c.kind == "withheld"
                    and c.exclude[0] not in FIXED_SIZE)
    name = withheld.exclude[0]
    report = {"verdict": {"status": "explained", "effects": ["joint_armature"], "params": {}, "explained": 1.0},
              "candidates": []}
    weak = score_case(withheld, report, {"set": 3.0, name: DETECTABLE_LAMBDA / 2})
    strong = score_case(withheld, report, {"set": 300.0, name: 300.0})
    assert weak["false_verdict"] and weak["below_limit"]
    assert strong["false_verdict"] and not strong["below_limit"]
    # strong on its own, but the named set as fitted is as close to the truth as these data can tell
    alike = score_case(withheld, report, {"set": 300.0, name: 300.0}, stand_in_lambda=DETECTABLE_LAMBDA / 2)
    apart = score_case(withheld, report, {"set": 300.0, name: 300.0}, stand_in_lambda=3 * DETECTABLE_LAMBDA)
    assert alike["false_verdict"] and alike["below_limit"] and alike["stand_in_lambda"] == DETECTABLE_LAMBDA / 2
    assert apart["false_verdict"] and not apart["below_limit"]


def test_wilson_intervals_match_the_published_values():
    # Newcombe 1998 (Stat. Med. 17), table I: 0/10 -> [0, 0.2775], 15/148 -> [0.0624, 0.1605]
    assert wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson(15, 148) == pytest.approx((0.0624, 0.1605), abs=1e-4)
    assert all(math.isnan(x) for x in wilson(0, 0))
    assert all(wilson(k, n)[0] <= k / n <= wilson(k, n)[1] for n in range(1, 80) for k in range(n + 1))


@given(st.floats(0.01, 0.999))
def test_the_oracle_lambda_inverts_the_oracle_power(accuracy):
    alpha = report_alpha(3.0)
    if accuracy <= alpha:
        return
    assert oracle_power(oracle_lambda(accuracy, alpha), alpha) == pytest.approx(accuracy, abs=1e-6)


def _row(kind, lam, correct, backend="mujoco", noise=0.02, **extra):
    return {"kind": kind, "weakest_lambda": lam, "correct": correct, "false_verdict": extra.pop("false", False),
            "backend": backend, "noise": noise, "status": "explained" if correct else "unexplained",
            "below_limit": extra.pop("below", False)}


def test_the_power_table_bins_by_lambda_and_measures_the_distance_from_the_oracle(tmp_path):
    rows = ([_row("single", 20.0, i < 8) for i in range(10)] + [_row("withheld", 2000.0, True)] + [_row("single", 500.0, True, "pybullet") for _ in range(5)]
            + [_row("withheld", 50.0, False, false=True)] + [_row("withheld", 5.0, False, false=True, below=True)]
            + [_row("clean", "", True), _row("clean", "", False)])
    summary = power_summary(rows, z=3.0)
    first = summary["bins"]["all"][0]
    assert first["lambda"] == [10.0, 30.0] and first["verdict_right"][:2] == [8, 10]
    assert first["set_named"][:2] == [8, 10]
    # an oracle reaches 0.8 at (z_alpha + z_0.8)^2 = (3 + 0.8416)^2
    assert first["oracle_lambda"] == pytest.approx((3 + 0.841621) ** 2, rel=1e-4)
    assert first["lambda_ratio"] == ["", pytest.approx(20.0 / (3 + 0.841621) ** 2, rel=1e-4)]
    assert summary["bins"]["all"][1]["false_verdicts"][:2] == [1, 1]
    assert summary["bins"]["all"][-1]["lambda_ratio"][0] == "<="  # every case right: a bound
    assert summary["withheld_below_limit"] == {"cases": 1, "explained": 0} and summary["no_lambda"]["cases"] == 0
    assert summary["clean"] == {"cases": 2, "false_verdicts": 1}
    assert [b["cases"] for b in summary["bins"]["pybullet"]] == [5]
    text = power_markdown(summary)
    assert "| 10–30 | 10 | 8/10 (0.80 [" in text and "## noise 2 %" in text
    power_figure(summary, tmp_path / "power.png")
    assert (tmp_path / "power.png").stat().st_size > 10_000


def test_the_baseline_is_compared_on_the_cases_it_was_scored_on():
    rows = [{**_row("single", 20.0, True), "baseline_status": "explained", "baseline_correct": i < 5,
             "baseline_false_verdict": False} for i in range(10)]
    rows += [{**_row("withheld", 20.0, True), "baseline_status": "explained", "baseline_correct": False,
              "baseline_false_verdict": True}]
    rows += [{**_row("single", 20.0, False), "baseline_status": "", "baseline_correct": "",
              "baseline_false_verdict": ""}]  # the kit alone: left out of the comparison
    comparison = baseline_comparison(rows, z=3.0)
    kit, base = comparison["kit"]["bins"]["all"][0], comparison["baseline"]["bins"]["all"][0]
    assert kit["verdict_right"][:2] == [11, 11] and base["verdict_right"][:2] == [5, 11]
    assert base["false_verdicts"][:2] == [1, 1] and kit["false_verdicts"][:2] == [0, 1]
    text = baseline_markdown(comparison)
    assert "| 10–30 | 11 | 11/11 (1.00 [" in text and "| 5/11 (0.45 [" in text
    assert baseline_markdown(None) == "" and baseline_comparison(rows[-1:]) is None


def test_two_suites_side_by_side_say_where_their_intervals_overlap():
    development = [_row("single", 20.0, True) for _ in range(10)] + [_row("single", 200.0, True) for _ in range(10)]
    test = [_row("single", 20.0, i < 5) for i in range(10)] + [_row("single", 200.0, i < 1) for i in range(10)]
    text = beside_markdown({"seed 1": power_summary(development, z=3.0), "seed 2": power_summary(test, z=3.0)})
    rows = {line.split(" | ")[0]: line for line in text.splitlines() if line.startswith("| 1")}
    # 10/10 [0.72, 1] against 5/10 [0.24, 0.76]: they overlap; against 1/10 [0.02, 0.40]: they do not
    assert "| 10/10 (1.00 [0.72, 1.00]) | 5/10 (0.50 [0.24, 0.76]) | yes |" in rows["| 10–30"]
    assert "| 10/10 (1.00 [0.72, 1.00]) | 1/10 (0.10 [0.02, 0.40]) | no |" in rows["| 100–1000"]

