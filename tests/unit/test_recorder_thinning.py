"""The recorder's rate limits: a chosen key keeps at most its rate, on its own cadence; other
keys keep everything; nonsense limits are refused before anything is recorded."""

from __future__ import annotations

import itertools

import pytest

from common import config
from common.errors import ConfigError
from services.recorder.record import RecorderConfig, Thinned


def kept(thin: Thinned, key: str, rate_hz: float, seconds: float, jitter_s: float = 0.0):
    n = round(seconds * rate_hz)
    return [i for i in range(n) if not thin(key, i / rate_hz + (jitter_s if i % 2 else 0.0))]


def test_a_limited_key_keeps_its_rate_on_a_steady_cadence_and_others_keep_everything():
    thin = Thinned({"kinbot/*/depth": 10.0})
    depth = kept(thin, "kinbot/r1/depth", 30.0, 10.0, jitter_s=0.008)
    assert len(depth) == 100
    assert {b - a for a, b in itertools.pairwise(depth)} == {3}
    assert len(kept(thin, "kinbot/r2/depth", 30.0, 1.0)) == 10  # each key on its own
    assert len(kept(thin, "kinbot/r1/pose", 30.0, 1.0)) == 30
    assert thin.dropped == 200 + 20


def test_rate_limits_come_from_the_params_and_bad_ones_are_refused():
    over = config.parse_overrides(['rate_limits={"kinbot/*/depth": 5}'])
    cfg = config.load(RecorderConfig, "recorder", overrides=over)
    assert cfg.rate_limits == {"kinbot/*/depth": 5.0}
    with pytest.raises(ConfigError):
        config.load(
            RecorderConfig,
            "recorder",
            overrides=config.parse_overrides(['rate_limits={"kinbot/*/depth": fast}']),
        )
    with pytest.raises(ConfigError):
        Thinned({"kinbot/*/depth": 0.0})
