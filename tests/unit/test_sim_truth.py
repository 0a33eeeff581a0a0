"""The simulator's truth stream: every sample while the robot moves, few while it stands."""

import numpy as np
import pytest

from common.errors import ConfigError
from services.sim.main import TruthGate

STEP_NS = 20_000_000  # truth_hz 50


def test_truth_goes_out_while_moving_and_settling_then_at_the_idle_rate():
    gate = TruthGate(idle_hz=5.0, settle_s=1.0)
    poses = [(0.01 * i, 0.0, 0.0) for i in range(10)]  # driving
    poses += [poses[-1]] * 150  # 3 s standing
    poses += [(0.1, 0.0, 0.001 * i) for i in range(1, 6)]  # turning in place
    sent = [i for i, p in enumerate(poses) if gate.due(p, i * STEP_NS)]
    assert sent[:60] == list(range(60))  # each moving sample and the first second at rest
    standing = [i for i in sent if 59 < i < 160]
    assert len(standing) == 10 and set(np.diff(standing)) == {10}
    assert sent[-5:] == list(range(160, 165))  # moving again: at once, every sample


def test_an_idle_rate_that_is_not_positive_is_refused():
    with pytest.raises(ConfigError, match="truth_idle_hz"):
        TruthGate(idle_hz=0.0)
