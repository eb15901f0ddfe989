"""The console command's device count: one XLA CPU device per core for `simulate` only."""

import pytest

from jaxengine_start import FLAG, cpu_device_flags


def test_simulate_gets_one_device_per_core():
    assert cpu_device_flags(["simulate", "--out", "a.h5"], {"JAXENGINE_CPU_DEVICES": "4"}) == (
        f"{FLAG}=4"
    )
    # global options before the verb; flags the user gave are kept
    flags = cpu_device_flags(
        ["--no-cache", "simulate"], {"JAXENGINE_CPU_DEVICES": "2", "XLA_FLAGS": "--xla_foo=1"}
    )
    assert flags == f"--xla_foo=1 {FLAG}=2"


def test_other_verbs_and_given_counts_are_left_alone():
    assert cpu_device_flags(["info", "run.h5"], {"JAXENGINE_CPU_DEVICES": "4"}) is None
    assert cpu_device_flags(["simulate"], {"XLA_FLAGS": f"{FLAG}=8"}) is None
    assert cpu_device_flags(["simulate"], {"JAXENGINE_CPU_DEVICES": "1"}) is None


def test_bad_device_count_names_the_variable():
    with pytest.raises(SystemExit, match="JAXENGINE_CPU_DEVICES='two'"):
        cpu_device_flags(["simulate"], {"JAXENGINE_CPU_DEVICES": "two"})
