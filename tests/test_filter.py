"""The decision rules: the probabilistic filter against brute force, its grammar and its
robustness to one wrong window, parameter validation, and the ``none``/``paper`` rules."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from walkintent.errors import ConfigError
from walkintent.online import (
    FilterParams,
    PostProcessor,
    ProbabilisticFilter,
    RawArgmax,
    decision_rule,
    postprocess,
)
from walkintent.online.filter import transition_matrix
from walkintent.online.rules import rule_decide

S, W, TR, TL = 0, 1, 2, 3
HZ = 15.0


def times(n: int) -> np.ndarray:
    return np.arange(n) / HZ


def random_probs(rng: np.random.Generator, n: int, sharp: float = 1.0) -> np.ndarray:
    return rng.dirichlet(np.full(4, sharp), size=n)


def one_hot(labels: list[int], confidence: float = 0.97) -> np.ndarray:
    out = np.full((len(labels), 4), (1 - confidence) / 3)
    out[np.arange(len(labels)), labels] = confidence
    return out


def brute_force_posteriors(rule: ProbabilisticFilter, probs: np.ndarray) -> np.ndarray:
    """P(s_t | x_1..x_t) by summing the probability of every state path (T <= 6)."""
    a = transition_matrix(rule.params)
    e = np.array([rule.emission(p) for p in probs])
    k = a.shape[0]
    out = []
    for t in range(1, len(probs) + 1):
        post = np.zeros(k)
        for path in itertools.product(range(k), repeat=t):
            weight = (1.0 / k) * e[0, path[0]]
            for i in range(1, t):
                weight *= a[path[i - 1], path[i]] * e[i, path[i]]
            post[path[-1]] += weight
        out.append(post / post.sum())
    return np.array(out)


@pytest.mark.parametrize(
    "params",
    [
        FilterParams(),
        FilterParams(dwell_s=0.3, emission_floor=0.5),
        FilterParams(class_prior=(0.55, 0.25, 0.1, 0.1), emission_floor=0.02, dwell_s=0.2),
    ],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_filter_equals_brute_force_forward(params: FilterParams, seed: int) -> None:
    rng = np.random.default_rng(seed)
    probs = random_probs(rng, 6, sharp=0.5)
    rule = ProbabilisticFilter(params)
    filtered = []
    for p, t in zip(probs, times(6), strict=True):
        rule.decide(p, t)
        filtered.append(rule.posterior)
    np.testing.assert_allclose(np.array(filtered), brute_force_posteriors(rule, probs), rtol=1e-10)


def test_transition_matrix_is_the_grammar() -> None:
    a = transition_matrix(FilterParams(dwell_s=2.0, rate_hz=15.0))
    np.testing.assert_allclose(a.sum(axis=1), 1.0)
    assert a[TR, TL] == a[TL, TR] == 0.0
    np.testing.assert_allclose(np.diag(a), 1 - 1 / 30)
    assert a[S, W] == pytest.approx(1 / 90) and a[TR, W] == pytest.approx(1 / 60)


def test_dropped_windows_use_the_matrix_power() -> None:
    probs = random_probs(np.random.default_rng(3), 2)
    rule = ProbabilisticFilter()
    rule.update(probs[0], 0.0)
    got = rule.update(probs[1], 3 / HZ)  # two windows missing
    alpha = (rule.emission(probs[0]) / rule.emission(probs[0]).sum()) @ np.linalg.matrix_power(
        transition_matrix(rule.params), 3
    )
    alpha *= rule.emission(probs[1])
    np.testing.assert_allclose(got, alpha / alpha.sum())


def _labels(rule: object, probs: np.ndarray) -> list[int]:
    rule.reset()  # type: ignore[attr-defined]
    return [rule_decide(rule, p, t) for p, t in zip(probs, times(len(probs)), strict=True)]


def _no_direct_turn_swap(labels: list[int]) -> bool:
    return all((a, b) not in ((TR, TL), (TL, TR)) for a, b in itertools.pairwise(labels))


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("params", [FilterParams(), FilterParams(dwell_s=0.1, emission_floor=1e-6)])
def test_filter_never_swaps_turn_directions(seed: int, params: FilterParams) -> None:
    rng = np.random.default_rng(seed)
    rule = ProbabilisticFilter(params)
    assert _no_direct_turn_swap(_labels(rule, random_probs(rng, 400, sharp=0.3)))
    alternating = one_hot([TR, TL] * 100, confidence=0.999)
    assert _no_direct_turn_swap(_labels(rule, alternating))
    blocks = one_hot(([TR] * int(rng.integers(1, 8)) + [TL] * int(rng.integers(1, 8))) * 30, 0.999)
    assert _no_direct_turn_swap(_labels(rule, blocks))


def test_one_wrong_window_is_never_locked_in() -> None:
    rule = ProbabilisticFilter()
    for wrong in (W, TR, TL):
        for confidence in (0.97, 1.0):
            stream = one_hot([S] * 60 + [wrong] + [S] * 60, confidence)
            assert _labels(rule, stream) == [S] * 121
    stream = one_hot([W] * 60 + [TL] + [W] * 30 + [TR] * 45 + [S] + [TR] * 30, 1.0)
    labels = _labels(rule, stream)
    assert labels[:91] == [W] * 91 and labels[-30:] == [TR] * 30


def test_a_sustained_change_switches_within_a_few_windows() -> None:
    rule = ProbabilisticFilter()
    stream = one_hot([S] * 60 + [W] * 60 + [TR] * 60 + [W] * 60 + [S] * 30, 0.97)
    labels = np.array(_labels(rule, stream))
    for start, cls in ((60, W), (120, TR), (180, W), (240, S)):
        switched = start + int(np.argmax(labels[start:] == cls))
        assert labels[switched] == cls and switched - start <= 3, (cls, switched - start)
        assert np.all(labels[switched : start + 30] == cls)
    # a wrong direction for a moment, then the right one: the right turn is reached within a
    # few windows, through walk (the paper's rule would have locked the wrong one in for 2 s,
    # then refused TL -> TR)
    stream = one_hot([W] * 60 + [TL] * 3 + [TR] * 40, 0.97)
    labels = _labels(rule, stream)
    assert TL in labels and _no_direct_turn_swap(labels)
    assert labels[-34:] == [TR] * 34


def test_hysteresis_needs_the_threshold() -> None:
    probs = np.array([[0.6, 0.4, 0, 0]] * 30 + [[0.45, 0.55, 0, 0]] * 30)
    plain = _labels(ProbabilisticFilter(dwell_s=0.2, emission_floor=0.5), probs)
    sticky = _labels(
        ProbabilisticFilter(dwell_s=0.2, emission_floor=0.5, switch_threshold=0.9), probs
    )
    assert W in plain and sticky == [S] * 60


@pytest.mark.parametrize("between", [W, S])
def test_hysteresis_corrects_a_wrong_turn_direction_through_the_class_between(between: int) -> None:
    """A wrong direction accepted at the onset, then the right one: walk and stop never hold
    half of the posterior, so the threshold alone would keep turn left for the whole turn; the
    decision steps through the more likely of them and reaches turn right."""
    rest = (1.0 - 0.9 - 0.06) / 2
    mixed = [0.0, 0.0, 0.0, 0.0]
    mixed[TR], mixed[between], mixed[TL] = 0.9, 0.06, rest
    mixed[({W, S} - {between}).pop()] = rest
    probs = np.array([[0.02, 0.94, 0.02, 0.02]] * 45 + [[0.02, 0.04, 0.04, 0.9]] * 8 + [mixed] * 45)
    labels = _labels(ProbabilisticFilter(dwell_s=3.0, switch_threshold=0.5), probs)
    assert labels[:45] == [W] * 45 and TL in labels[45:53]
    assert _no_direct_turn_swap(labels) and labels[-30:] == [TR] * 30
    first_right = labels.index(TR)
    assert labels[first_right - 1] == between  # one window of the class between
    # before this step, the threshold held the wrong direction: argmax among allowed, gated
    held, current = ProbabilisticFilter(dwell_s=3.0, switch_threshold=0.5), None
    out = []
    for row, t in zip(probs, times(len(probs)), strict=True):
        alpha = held.update(row, t)
        if current is None:
            current = int(np.argmax(alpha))
        else:
            masked = np.where(held._allowed[current], alpha, -1.0)
            best = int(np.argmax(masked))
            current = best if best != current and alpha[best] >= 0.5 else current
        out.append(current)
    assert out[-30:] == [TL] * 30  # the missed turn this rule prevents


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"dwell_s": 0.0}, "dwell_s"),
        ({"dwell_s": 0.05}, "dwell_s"),  # not more than one window at 15 Hz
        ({"rate_hz": -1.0}, "rate_hz"),
        ({"emission_floor": 0.0}, "emission_floor"),
        ({"emission_floor": 1.5}, "emission_floor"),
        ({"switch_threshold": 1.0}, "switch_threshold"),
        ({"class_prior": (0.5, 0.5)}, "class_prior"),
        ({"class_prior": (0.5, 0.5, 0.0, 0.0)}, "class_prior"),
        ({"forbidden": ((2, 2),)}, "forbidden"),
        ({"forbidden": ((2, 7),)}, "forbidden"),
        ({"num_classes": 1}, "num_classes"),
    ],
)
def test_parameter_errors_name_the_parameter(kwargs: dict, name: str) -> None:
    with pytest.raises(ConfigError, match=name):
        FilterParams(**kwargs)
    with pytest.raises(ConfigError, match=name):
        decision_rule("filter", **kwargs)


def test_registry_errors_and_bad_inputs() -> None:
    with pytest.raises(ConfigError, match="unknown decision rule 'viterbi'.*paper, filter, none"):
        decision_rule("viterbi")
    with pytest.raises(ConfigError, match="dwel_s"):
        decision_rule("filter", dwel_s=1.0)
    with pytest.raises(ConfigError, match="'none' takes no parameters"):
        decision_rule("none", min_duration_s=1.0)
    with pytest.raises(ConfigError, match="paper"):
        decision_rule("paper", bogus=1)
    rule = ProbabilisticFilter()
    with pytest.raises(ValueError, match="expects 4 probabilities"):
        rule.decide([0.5, 0.5], 0.0)
    rule.decide([1, 0, 0, 0], 1.0)
    with pytest.raises(ValueError, match="must not go back"):
        rule.decide([1, 0, 0, 0], 0.5)


def test_none_is_the_raw_argmax() -> None:
    probs = random_probs(np.random.default_rng(7), 300, sharp=0.5)
    rule = decision_rule("none")
    assert isinstance(rule, RawArgmax) and rule.config() == {}
    assert _labels(rule, probs) == list(probs.argmax(axis=1))


def test_paper_is_the_existing_post_processor() -> None:
    rng = np.random.default_rng(11)
    probs = random_probs(rng, 400, sharp=0.3)
    rule = decision_rule("paper")
    assert isinstance(rule, PostProcessor) and rule.name == "paper"
    assert rule.config() == {"min_duration_s": 2.0, "forbidden": [[TR, TL], [TL, TR]]}
    raw = probs.argmax(axis=1)
    np.testing.assert_array_equal(_labels(rule, probs), postprocess(raw, times(len(raw))))
    short = decision_rule("paper", min_duration_s=0.5)
    np.testing.assert_array_equal(_labels(short, probs), postprocess(raw, times(400), 0.5))


def test_filter_config_is_json_ready() -> None:
    import json

    config = decision_rule("filter", dwell_s=1.5).config()
    assert json.loads(json.dumps(config))["dwell_s"] == 1.5
    assert config["forbidden"] == [[TR, TL], [TL, TR]] and config["switch_threshold"] == 0.0


def test_decoder_takes_a_rule_object_and_the_old_keyword() -> None:
    from walkintent.export import PreprocessingContract
    from walkintent.online import StreamingDecoder, rule_for

    contract = PreprocessingContract(input_form="dif", image_size=16, model="tiny")
    net = lambda batch: np.zeros((1, 4))  # noqa: E731  (never called here)
    filt = decision_rule("filter")
    assert StreamingDecoder(net, contract, filt).rule is filt
    old = PostProcessor(0.0, ())
    decoder = StreamingDecoder(net, contract, postprocessor=old)
    assert decoder.rule is old and decoder.postprocessor is old
    assert isinstance(StreamingDecoder(net, contract).rule, PostProcessor)
    with pytest.raises(TypeError, match="not both"):
        StreamingDecoder(net, contract, filt, postprocessor=old)
    assert rule_for("paper", 0.0).config() == {"min_duration_s": 0.0, "forbidden": []}
    assert isinstance(rule_for("filter"), ProbabilisticFilter)
    assert isinstance(rule_for("none"), RawArgmax)

    class StepOnly:  # an older rule object: step(raw_class, time_s) only
        def step(self, raw_class: int, time_s: float) -> int:
            return raw_class + 10

    assert rule_decide(StepOnly(), np.array([0.1, 0.7, 0.1, 0.1]), 0.0) == 11


def test_the_filter_parameters_are_the_config_section() -> None:
    """One place: the filter's parameters are the config's ``online.filter`` (declared and
    checked there), each one settable with ``--set online.filter.<name>``."""
    from dataclasses import fields

    from walkintent.config import FilterConfig, online_config
    from walkintent.online.rules import rule_params

    assert FilterParams is FilterConfig
    names = [f.name for f in fields(FilterParams)]
    assert list(decision_rule("filter").config()) == names
    settings = [f"online.filter.{name}={value}" for name, value in zip(
        names, ["1.5", "10", "0.2", "[0.4,0.3,0.15,0.15]", "0.5", "[[2,3]]", "4"], strict=True
    )]  # fmt: skip
    params = rule_params("filter", online_config(None, settings))
    assert set(params) == set(names)
    rule = decision_rule("filter", **params)
    assert rule.params.dwell_s == 1.5 and rule.params.rate_hz == 10.0
    assert rule.config()["forbidden"] == [[TR, TL]]
