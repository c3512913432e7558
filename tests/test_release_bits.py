"""The numbers of the last release, bit for bit: the paper run, a noisy run, pick_and_place,
mission_square, a campaign and a tune (benchmarks/release_bits.py, its hashes recorded at release
b47cde3 in tests/data/release_bits.json). An architecture change that moves a single bit of any of
them fails here; a deliberate change of the numbers re-records the file and says why in its commit.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RECORDED = json.loads((ROOT / "tests" / "data" / "release_bits.json").read_text())
_spec = importlib.util.spec_from_file_location("release_bits", ROOT / "benchmarks" / "release_bits.py")
bits = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bits)


@pytest.mark.parametrize("name", sorted(RECORDED["runs"]))
def test_a_run_is_the_releases_bit_for_bit(name):
    now = bits.runs_of([name])[name]
    assert now["columns"] == RECORDED["runs"][name]["columns"]
    assert now["log"] == RECORDED["runs"][name]["log"]


def test_a_campaign_is_the_releases_bit_for_bit():
    assert bits.campaign() == RECORDED["campaign"]


def test_a_tune_is_the_releases_bit_for_bit():
    assert bits.tune() == RECORDED["tune"]
