"""Rollout metrics against hand-computed episodes (DESIGN §7, Habitat-lab's
definitions), their edge cases, and the aggregation with bootstrap intervals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pixnav_bench.errors import MetricError
from pixnav_bench import metrics
from pixnav_bench.metrics import aggregate, episode_metrics, episode_record, paired_difference, walked_length


def test_success_spl_soft_spl_hand_computed():
    # l = 4, walked 5, ended 0.5 m away after stop: SPL = 4/5, soft = (1 - 0.5/4) * 4/5 = 0.7
    m = episode_metrics(4.0, 5.0, 0.5, True)
    assert m == {"success": True, "spl": pytest.approx(0.8, abs=1e-12),
                 "soft_spl": pytest.approx(0.7, abs=1e-12), "dtg": 0.5}
    # walked less than l (it stopped short): failure, soft SPL uses max(l, p) = l
    m = episode_metrics(4.0, 2.0, 2.5, True)
    assert m["success"] is False and m["spl"] == 0.0
    assert m["soft_spl"] == pytest.approx(1 - 2.5 / 4, abs=1e-12)
    # ended farther than it started: progress factor clipped at 0
    assert episode_metrics(2.0, 3.0, 2.7, True)["soft_spl"] == 0.0


def test_success_boundary_is_inclusive():
    assert episode_metrics(3.0, 3.0, 1.0, True)["success"] is True
    assert episode_metrics(3.0, 3.0, 1.0 + 1e-9, True)["success"] is False
    assert episode_metrics(3.0, 3.0, 1.4, True, success_distance=1.5)["success"] is True


def test_end_on_another_island():
    m = episode_metrics(3.0, 2.0, math.inf, False)
    assert m["success"] is False and m["spl"] == 0.0 and m["soft_spl"] == 0.0
    assert math.isinf(m["dtg"])
    rec = episode_record("e", 3.0, 2.0, math.inf, False, 64, [0.01])
    assert rec["dtg"] is None  # strict JSON has no infinity


def test_agent_that_never_moves_gets_nothing():
    m = episode_metrics(2.5, 0.0, 2.5, True)
    assert m["success"] is False and m["spl"] == 0.0 and m["soft_spl"] == 0.0


def test_wanderer_that_never_stops():
    # 64 forward steps of 0.25 m, ends 0.8 m from the goal, never calls stop
    m = episode_metrics(2.0, 16.0, 0.8, False)
    assert m["success"] is True and m["spl"] == pytest.approx(2.0 / 16.0)
    assert m["soft_spl"] == pytest.approx((1 - 0.8 / 2.0) * 2.0 / 16.0)
    m = episode_metrics(2.0, 16.0, 0.8, False, require_stop=True)
    assert m["success"] is False and m["spl"] == 0.0
    # Habitat's soft SPL does not depend on stop
    assert m["soft_spl"] == pytest.approx((1 - 0.8 / 2.0) * 2.0 / 16.0)


def test_require_stop_with_a_stop():
    a = episode_metrics(3.0, 3.5, 0.3, True, require_stop=True)
    b = episode_metrics(3.0, 3.5, 0.3, True, require_stop=False)
    assert a == b and a["success"] is True and a["spl"] == pytest.approx(3.0 / 3.5)


@pytest.mark.parametrize("args, field", [
    ((0.0, 0.0, 0.0, True), "l"),          # Habitat divides by l: undefined, not papered over
    ((math.inf, 1.0, 0.5, True), "l"),
    ((-1.0, 1.0, 0.5, True), "l"),
    ((3.0, -0.1, 0.5, True), "path_length"),
    ((3.0, math.nan, 0.5, True), "path_length"),
    ((3.0, 1.0, math.nan, True), "d_T"),
    ((3.0, 1.0, -0.2, True), "d_T"),
    ((True, 1.0, 0.5, True), "l"),
    ((3.0, 1.0, 0.5, 1), "stop_called"),
])
def test_undefined_inputs_raise_naming_the_field(args, field):
    with pytest.raises(MetricError) as e:
        episode_metrics(*args)
    assert e.value.field == field and str(e.value).startswith(field)


def test_walked_length_sums_3d_steps():
    pos = np.array([[0, 0, 0], [3, 4, 0], [3, 4, 12], [3, 4, 12]], dtype=np.float32)
    assert walked_length(pos) == pytest.approx(17.0)
    with pytest.raises(MetricError):
        walked_length(np.zeros((3, 2)))


def _rec(i, l, success, p=None, d=None, stop=True, times=(0.01, 0.02)):
    d = (0.5 if success else 2.0) if d is None else d
    return episode_record(f"ep{i}", l, l if p is None else p, d, stop, len(times), list(times))


def test_aggregate_hand_computed_groups():
    recs = [_rec(0, 2.0, True, p=4.0),            # easy: SPL 0.5
            _rec(1, 2.0, False, d=math.inf),      # easy: island
            _rec(2, 4.0, True),                   # medium: SPL 1
            _rec(3, 6.0, False, d=3.0, stop=False, times=(0.1,))]  # hard
    a = aggregate(recs)
    assert a["overall"]["episodes"] == 4 and a["unbinned"] == 0
    assert [a[g]["episodes"] for g in ("easy", "medium", "hard")] == [2, 1, 1]
    assert a["overall"]["sr"]["mean"] == pytest.approx(0.5)
    assert a["easy"]["sr"]["mean"] == pytest.approx(0.5)
    assert a["easy"]["spl"]["mean"] == pytest.approx(0.25)
    assert a["medium"]["spl"]["mean"] == pytest.approx(1.0)
    soft_easy = ((1 - 0.5 / 2) * 0.5 + 0.0) / 2
    assert a["easy"]["soft_spl"]["mean"] == pytest.approx(soft_easy)
    # DTG: mean over the finite ends, infinities counted beside it
    assert a["overall"]["dtg"] == {"mean": pytest.approx((0.5 + 0.5 + 3.0) / 3), "ci95": a["overall"]["dtg"]["ci95"],
                                   "finite": 3, "infinite": 1}
    assert a["easy"]["dtg"]["mean"] == pytest.approx(0.5) and a["easy"]["dtg"]["infinite"] == 1
    assert a["overall"]["stop_rate"] == pytest.approx(0.75)
    times = [0.01, 0.02] * 3 + [0.1]
    assert a["overall"]["step_time_s"]["mean"] == pytest.approx(np.mean(times))
    assert a["overall"]["step_time_s"]["p95"] == pytest.approx(np.percentile(times, 95))
    assert a["overall"]["step_time_s"]["steps"] == 7
    # a group with one episode has a degenerate interval at its value
    assert a["medium"]["sr"]["ci95"] == [1.0, 1.0]


def test_empty_group_and_unbinned_episodes():
    recs = [_rec(0, 2.0, True), _rec(1, 9.0, True)]  # 9 m is in no difficulty
    a = aggregate(recs)
    assert a["unbinned"] == 1 and a["overall"]["episodes"] == 2
    assert a["hard"]["episodes"] == 0 and a["hard"]["sr"] == {"mean": None, "ci95": None}
    assert a["medium"]["step_time_s"]["mean"] is None


def test_bootstrap_is_deterministic_and_sized_right():
    rng = np.random.default_rng(7)
    recs = [_rec(i, float(rng.uniform(1.2, 7.8)), bool(rng.random() < 0.5)) for i in range(400)]
    a, b = aggregate(recs), aggregate(recs)
    assert a == b
    lo, hi = a["overall"]["sr"]["ci95"]
    p = a["overall"]["sr"]["mean"]
    assert lo < p < hi
    # percentile bootstrap of a proportion ~ the normal interval 2 * 1.96 * sqrt(p(1-p)/n)
    assert hi - lo == pytest.approx(2 * 1.96 * math.sqrt(p * (1 - p) / 400), rel=0.15)
    other = aggregate(recs, seed=1)["overall"]
    assert other["soft_spl"]["ci95"] != a["overall"]["soft_spl"]["ci95"]  # the seed is really used
    assert a["bootstrap"] == {"method": "percentile", "level": 0.95, "resamples": 2000, "seed": 0}
    # the interval of a group does not depend on the other groups' episodes
    easy = [r for r in recs if r["difficulty"] == "easy"]
    assert aggregate(easy)["easy"] == a["easy"]


def test_aggregate_rejects_inconsistent_records():
    good = _rec(0, 2.0, True)
    with pytest.raises(MetricError, match="difficulty"):
        aggregate([dict(good, difficulty="hard")])
    with pytest.raises(MetricError, match="appears more than once"):
        aggregate([good, dict(good)])
    with pytest.raises(MetricError, match=r"episodes\[0\]\.spl"):
        aggregate([dict(good, spl=1.5)])
    with pytest.raises(MetricError, match="missing"):
        aggregate([{k: v for k, v in good.items() if k != "stop_called"}])
    with pytest.raises(MetricError, match="step_times_s"):
        aggregate([dict(good, step_times_s=[0.1, "x"])])


def test_paired_difference_hand_computed_and_mcnemar_exact():
    from scipy.stats import binomtest

    a = [_rec(i, 2.0, i < 9) for i in range(10)] + [_rec(10 + i, 4.0, i < 2) for i in range(4)]
    b = [_rec(i, 2.0, i < 3) for i in range(10)] + [_rec(10 + i, 4.0, i < 3) for i in range(4)]
    d = paired_difference(a, b)
    easy, medium = d["easy"], d["medium"]
    assert (easy["episodes"], easy["sr_a"], easy["sr_b"]) == (10, 0.9, 0.3)
    assert easy["sr"]["mean"] == pytest.approx(0.6) and (easy["a_only"], easy["b_only"]) == (6, 0)
    assert easy["mcnemar_p"] == pytest.approx(binomtest(0, 6, 0.5).pvalue)  # 2 / 2**6
    lo, hi = easy["sr"]["ci95"]
    assert 0.0 < lo < 0.6 < hi <= 0.9  # the paired interval: only the discordant episodes vary
    assert (medium["a_only"], medium["b_only"], medium["mcnemar_p"]) == (0, 1, 1.0)
    assert d["hard"] == {"episodes": 0} and d["overall"]["episodes"] == 14
    assert paired_difference(a, b) == d  # seeded: the same numbers every time
    same = paired_difference(a, a)["overall"]
    assert same["sr"] == {"mean": 0.0, "ci95": [0.0, 0.0]} and same["mcnemar_p"] == 1.0
    for k in (15, 6), (4, 14), (24, 29):
        assert metrics._mcnemar_p(*k) == pytest.approx(binomtest(min(k), sum(k), 0.5).pvalue)


def test_paired_difference_needs_the_same_episodes():
    a = [_rec(i, 2.0, True) for i in range(3)]
    with pytest.raises(MetricError, match="1 episode"):
        paired_difference(a, a[:2])
    with pytest.raises(MetricError, match="more than once"):
        paired_difference(a + a[:1], a + a[:1])
