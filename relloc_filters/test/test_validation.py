"""relloc_filters.validation: each check accepts good input unchanged and
rejects bad input with its stable reason."""

from __future__ import annotations

import math

import numpy as np
import pytest

from relloc_filters import validation as v


def reason(fn, *args, **kwargs) -> str:
    with pytest.raises(v.Rejected) as info:
        fn(*args, **kwargs)
    return info.value.reason


def test_finite_array_and_shape():
    assert np.array_equal(v.finite_array([1, 2, 3], "p", (3,)), [1.0, 2.0, 3.0])
    assert v.finite_array(list(range(9)), "P", (3, 3)).shape == (3, 3)
    assert reason(v.finite_array, [1, math.nan, 3], "p", (3,)) == "non_finite"
    assert reason(v.finite_array, [1, math.inf], "p") == "non_finite"
    assert reason(v.finite_array, [1, 2], "p", (3,)) == "bad_shape"
    assert reason(v.finite_array, ["a"], "p") == "bad_value"


def test_scalars():
    assert v.finite_scalar(2.5, "r", strictly_positive=True) == 2.5
    assert reason(v.finite_scalar, 0.0, "r", strictly_positive=True) == "bad_value"
    assert reason(v.finite_scalar, -1.0, "var", minimum=0.0) == "bad_value"
    assert reason(v.finite_scalar, math.nan, "r") == "non_finite"


def test_covariance_checks():
    P = np.diag([1.0, 2.0, 3.0])
    assert np.array_equal(v.covariance(P, "P", 3), P)
    asym = P.copy()
    asym[0, 1] = 0.5
    assert reason(v.covariance, asym, "P", 3) == "not_symmetric"
    indefinite = np.array([[1.0, 2.0], [2.0, 1.0]])
    assert reason(v.covariance, indefinite, "P", 2) == "not_positive_definite"
    assert reason(v.covariance, np.zeros((3, 3)), "P", 3) == "not_positive_definite"
    # rows of zeros mean "not estimated" when allowed (roll/pitch of a 2.5D pose)
    Q = np.zeros((6, 6))
    Q[0, 0] = Q[1, 1] = Q[2, 2] = Q[5, 5] = 0.1
    assert np.array_equal(v.covariance(Q, "pose", 6, allow_zero_rows=True), Q)
    Q[5, 5] = -0.1
    assert reason(v.covariance, Q, "pose", 6, allow_zero_rows=True) == "not_positive_definite"


def test_quaternion():
    q = v.quaternion_wxyz([1.0, 0.0, 0.0, 0.0], "q")
    assert np.array_equal(q, [1.0, 0.0, 0.0, 0.0])
    assert reason(v.quaternion_wxyz, [0, 0, 0, 0], "q") == "zero_quaternion"
    assert reason(v.quaternion_wxyz, [2, 0, 0, 0], "q") == "bad_value"
    assert reason(v.quaternion_wxyz, [math.nan, 0, 0, 1], "q") == "non_finite"


def test_robot_ids():
    assert v.robot_id(3, "target", known=[1, 2, 3]) == 3
    assert reason(v.robot_id, 0, "target") == "bad_value"
    assert reason(v.robot_id, 70000, "target") == "bad_value"
    assert reason(v.robot_id, 9, "target", known=[1, 2, 3]) == "unknown_robot"
    v.unique_ids([1, 2, 3], "tracks")
    assert reason(v.unique_ids, [1, 2, 1], "tracks") == "duplicate_robot"
    assert reason(v.max_count, 300, 256, "tracks") == "too_many"


def test_stamp_guard_order_future_age_and_reset():
    g = v.StampGuard(max_future=0.5, max_age=5.0, reset_backwards=2.0)
    assert g.check(10.0, now=10.0) == "ok"
    assert g.check(10.1, now=10.1) == "ok"
    assert reason(g.check, 10.05, now=10.2) == "time_backwards"
    assert g.last == pytest.approx(10.1)  # a rejected stamp changes nothing
    assert reason(g.check, 11.0, now=10.2) == "stamp_in_future"
    assert reason(g.check, 1.0, now=10.2) == "stamp_too_old"
    # a jump back of more than reset_backwards (bag loop) asks for a reset
    assert g.check(3.0) == "reset"
    assert g.last == 3.0
    assert g.check(3.1) == "ok"
    tolerant = v.StampGuard(allow_out_of_order=True)
    tolerant.check(5.0)
    assert tolerant.check(4.9) == "ok" and tolerant.last == 5.0


def test_rate_limiter_allows_burst_then_rate():
    rl = v.RateLimiter(max_rate=10.0, burst=3.0)
    for _ in range(3):
        rl.check(0.0)
    assert reason(rl.check, 0.0) == "rate_exceeded"
    rl.check(0.1)  # one token refilled after 0.1 s at 10 Hz


def test_reject_counter():
    c = v.RejectCounter()
    c.add("range_bearing", v.Rejected("non_finite", "range is nan"))
    c.add("range_bearing", v.Rejected("non_finite", "range is nan"))
    c.add("odom", v.Rejected("time_backwards", "..."))
    assert c.total() == 3
    assert c.as_dict() == {"odom/time_backwards": 1, "range_bearing/non_finite": 2}


def test_nonzero_vector():
    assert np.array_equal(v.nonzero_vector([0.0, 0.0, 9.8], "acc"), [0.0, 0.0, 9.8])
    assert reason(v.nonzero_vector, [0.0, 0.0, 0.0], "acc") == "zero_vector"
    assert reason(v.nonzero_vector, [0.0, math.nan, 1.0], "acc") == "non_finite"
    assert reason(v.nonzero_vector, [1.0, 2.0], "acc") == "bad_shape"


def test_stamp_guard_reset_needs_confirmation():
    g = v.StampGuard(reset_backwards=2.0, reset_confirm=3)
    assert g.check(100.0) == "ok"
    # one late message: rejected, and the old timeline continues
    assert reason(g.check, 50.0) == "time_backwards"
    assert g.check(100.1) == "ok"
    assert reason(g.check, 10.0) == "time_backwards"
    assert reason(g.check, 10.1) == "time_backwards"
    assert g.check(10.2) == "reset" and g.last == pytest.approx(10.2)
    assert g.check(10.3) == "ok"
    # a non-monotone run of old stamps starts the count again
    assert reason(g.check, 1.0) == "time_backwards"
    assert reason(g.check, 0.5) == "time_backwards"
    assert reason(g.check, 0.6) == "time_backwards"
    assert g.check(0.7) == "reset"
    g.forget()
    assert g.check(1000.0) == "ok"


@pytest.mark.parametrize(
    "value",
    [
        [1.0, 2.0, 3.0],
        (1, 2, 3),
        np.array([0.5, -0.5, 9.8]),
        np.array([[0.5, -0.5, 9.8]]),
        [0.0, 0.0, 0.0],
        [math.nan, 0.0, 1.0],
        [math.inf, -math.inf, 1.0],
        [1e308, 1e308, 0.0],
        [150.0, 0.0, 0.0],
        [1.0, 2.0],
        [1.0, 2.0, 3.0, 4.0],
        ["a", "b", "c"],
        "abc",
        None,
        [[1.0], [2.0], [3.0]],
    ],
)
@pytest.mark.parametrize("nonzero", [False, True])
def test_vector3_agrees_with_the_array_checks(value: object, nonzero: bool) -> None:
    """validation.vector3 (the 1 kHz path) gives the values, or the reason, of
    nonzero_vector (if asked) followed by bounded_array."""

    def general() -> list[float]:
        a = v.nonzero_vector(value, "x") if nonzero else v.finite_array(value, "x", (3,))
        return v.bounded_array(a, "x", 100.0, (3,)).tolist()

    try:
        expected: object = general()
    except v.Rejected as e:
        expected = e.reason
    try:
        got: object = v.vector3(value, "x", 100.0, nonzero=nonzero)  # type: ignore[arg-type]
    except v.Rejected as e:
        got = e.reason
    assert got == expected
