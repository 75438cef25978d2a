"""The fuzz suite, CI profile: each target of tests/fuzz/targets.py with a few hundred
hypothesis examples (about 3,000 in all, ~10 s). ``ROBBIT_FUZZ_EXAMPLES=N`` runs N
per target; benchmarks/soak.py runs >= 100,000 inputs per target with the same code."""

import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.fuzz import cpp
from tests.fuzz.targets import (HOST_TYPES, SlcanRig, brake_stream, check_brake_client, check_brake_parser,
                                check_epos2_commissioning, check_epos2_running, check_lab_config,
                                gen_brake_client, gen_brake_parser, gen_epos2, gen_lab_config, gen_slcan_line)

N = int(os.environ.get("ROBBIT_FUZZ_EXAMPLES", "200"))
CI = settings(max_examples=N, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow])
RNG = st.randoms(use_true_random=False)


@CI
@given(RNG)
def test_brake_frames_python_parser(rng):
    check_brake_parser(gen_brake_parser(rng))


@CI
@given(st.binary(max_size=200), st.binary(max_size=200))
def test_brake_frames_python_parser_raw_bytes(pre, post):
    check_brake_parser((pre, (0x84, 7, b"\x01\x02\x03\x04\x05\x06\x07"), post))


@CI
@given(RNG)
def test_brake_client_python(rng):
    check_brake_client(gen_brake_client(rng))


@CI
@given(RNG)
def test_epos2_client_frames_while_running(rng):
    check_epos2_running(gen_epos2(rng))


@CI
@given(RNG)
def test_epos2_client_frames_during_commissioning(rng):
    check_epos2_commissioning(gen_epos2(rng))


@pytest.fixture(scope="module")
def slcan_rig():
    rig = SlcanRig()
    yield rig
    rig.close()


@CI
@given(line=st.one_of(st.builds(gen_slcan_line, RNG),
                      st.binary(max_size=40).map(lambda b: b.replace(b"\r", b"").replace(b"\a", b""))))
def test_slcan_lines_on_pythoncans_slcan(slcan_rig, line):
    slcan_rig.check(line)


@pytest.fixture(scope="module")
def brake_cpp(tmp_path_factory):
    try:
        return cpp.build(tmp_path_factory.mktemp("fuzz_cpp"))
    except RuntimeError as e:
        pytest.fail("the C++ brake core must build with ASan/UBSan for the fuzz suite: %s" % e)


def test_brake_frames_cpp_core_under_sanitizers_matches_python(brake_cpp):
    import random

    rng = random.Random(16)
    inputs = [brake_stream(rng, HOST_TYPES) for _ in range(max(N, 200) * 4)]
    inputs += [bytes(rng.randrange(256) for _ in range(rng.randrange(64))) for _ in range(max(N, 200))]
    cpp.check_against_python(inputs, cpp.run_batch(brake_cpp, inputs))
