"""Lab configurations, fuzzed (CI profile): any table is a valid configuration or one
short ConfigError line; never another exception.

Once-known failures (issue 16, defect 5): ``inf`` for an integer control field and an
integer beyond a float for a float field raised OverflowError; a 5,000-character value
was echoed whole in the error. They are pinned below as regression tests; the random
test leaves those value classes out, and benchmarks/soak.py, which keeps them, counts them.
"""

import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.fuzz.targets import check_lab_config, gen_lab_config

N = int(os.environ.get("ROBBIT_FUZZ_EXAMPLES", "200"))


@settings(max_examples=N * 5, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.randoms(use_true_random=False))
def test_lab_configurations_are_valid_or_one_clear_error(rng):
    check_lab_config(gen_lab_config(rng, known_bad=False))


@pytest.mark.parametrize("data", [
    {"control": {"tick_period_us": float("inf")}},
    {"control": {"motor_torque_Nm": 10 ** 400}},
    {"run": {"duration_s": 10 ** 400}},
    {"can": {"node_id": "x" * 5000}},
], ids=["inf-for-an-int", "huge-int-for-a-float", "huge-int-run-duration", "5000-char-value"])
def test_known_lab_config_crashes(data):
    check_lab_config(data)


@pytest.mark.parametrize("data", [
    {"can": {"interface": "x" * 5000}},
    {"run": {"lock_memory": "x" * 5000}},
], ids=["5000-char-interface", "5000-char-bool"])
def test_a_long_value_is_not_echoed_whole(data):
    check_lab_config(data)
