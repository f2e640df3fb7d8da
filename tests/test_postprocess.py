"""The paper's post-processing rule on hand-written decision sequences."""

import numpy as np
import pytest

from walkintent.errors import ConfigError
from walkintent.online import PostProcessor, postprocess

S, W, TR, TL = 0, 1, 2, 3
HZ = 15.0


def times(n: int) -> np.ndarray:
    return np.arange(n) / HZ


def test_a_clean_stream_passes_unchanged_and_undelayed():
    raw = [S] * 40 + [W] * 40 + [TR] * 31 + [W] * 40 + [S] * 10
    np.testing.assert_array_equal(postprocess(raw, times(len(raw))), raw)


def test_flicker_shorter_than_the_minimum_duration_is_removed():
    raw = [S] * 40 + [W] * 3 + [S] * 2 + [W] * 40
    out = postprocess(raw, times(len(raw)))
    # walk accepted on its first proposal; the 2-frame stop flicker inside the first 2 s dropped
    np.testing.assert_array_equal(out, [S] * 40 + [W] * 45)


def test_change_is_accepted_exactly_when_the_previous_action_reaches_two_seconds():
    raw = [S] * 30 + [W] * 5 + [TR] * 40
    out = postprocess(raw, times(len(raw)))
    assert out[30] == W  # stop lasted 30 decisions = 2.0 s: accepted at once
    # TR proposed 5 decisions (0.33 s) after walk was accepted: dropped until walk has lasted 2 s
    assert (out[35:60] == W).all() and out[60] == TR


def test_turn_right_never_directly_follows_turn_left():
    raw = [TL] * 40 + [TR] * 40 + [W] * 5
    out = postprocess(raw, times(len(raw)))
    np.testing.assert_array_equal(out[:80], [TL] * 80)
    assert out[80] == W


def test_disabled_rule_is_identity():
    raw = [S, W, S, TR, TL, W]
    np.testing.assert_array_equal(postprocess(raw, times(6), 0.0, ()), raw)


def test_durations_use_timestamps_not_decision_counts():
    # 3 decisions, 1.5 s apart: the change at 3.0 s is allowed although only 2 decisions passed
    out = postprocess([S, S, W], [0.0, 1.5, 3.0])
    np.testing.assert_array_equal(out, [S, S, W])
    out = postprocess([S, S, W], [0.0, 0.5, 1.0])
    np.testing.assert_array_equal(out, [S, S, S])


def test_stateful_form_matches_and_resets():
    raw = [S] * 31 + [W] * 2 + [S] * 40
    pp = PostProcessor()
    first = [pp.step(c, t) for c, t in zip(raw, times(len(raw)), strict=True)]
    pp.reset()
    assert pp.current is None
    second = [pp.step(c, t) for c, t in zip(raw, times(len(raw)), strict=True)]
    assert first == second == list(postprocess(raw, times(len(raw))))


def test_a_window_without_a_unique_maximum_keeps_the_accepted_action():
    # the kinematic decoder's "no measurement" is uniform; argmax alone would propose stop
    pp = PostProcessor()
    clear_walk = np.array([0.05, 0.85, 0.05, 0.05])
    uniform = np.full(4, 0.25)
    tie = np.array([0.45, 0.1, 0.45, 0.0])
    decided = [pp.decide(p, t) for p, t in zip([clear_walk] * 40 + [uniform] * 40 + [tie] * 5,
                                               times(85), strict=True)]  # fmt: skip
    assert decided == [W] * 85
    pp.reset()  # the first window is accepted as it is, a tie included (argmax: lowest index)
    assert pp.decide(uniform, 0.0) == S
    assert pp.decide(np.array([0.1, 0.1, 0.7, 0.1]), 2.0) == TR  # a unique maximum still counts


def test_bad_arguments():
    with pytest.raises(ConfigError):
        PostProcessor(min_duration_s=-1)
    with pytest.raises(ValueError):
        postprocess([0, 1], [0.0])
    pp = PostProcessor()
    pp.step(0, 1.0)
    with pytest.raises(ValueError):
        pp.step(0, 0.5)
