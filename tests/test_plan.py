"""The speed planner of paper §6 (Eq. 15) and its step-length model."""

import numpy as np
import pytest
from scipy.optimize import minimize

from terrain_runner.plan import StepLengthModel, estimate_steps, plan_on_stance, plan_speeds

MODEL = StepLengthModel(0.2, 0.17)


def objective(x, D, v0, u_h, v_in, w_u, w_v):
    v = np.append(x, v_in)
    u = D - MODEL(v).sum()
    dv = np.diff(np.concatenate([[v0], v]))
    return w_u * (u - u_h) ** 2 + np.sum(w_v * dv**2)


def test_fit_recovers_a_line_and_rejects_bad_input():
    v = np.linspace(2, 5, 9)
    m = StepLengthModel.fit(v, 0.31 * v + 0.12)
    assert m.a == pytest.approx(0.31) and m.b == pytest.approx(0.12)
    with pytest.raises(ValueError, match="two distinct speeds"):
        StepLengthModel.fit([3.0, 3.0], [0.8, 0.8])
    with pytest.raises(ValueError, match="speeds but"):
        StepLengthModel.fit([3.0, 4.0], [0.8])
    with pytest.raises(ValueError, match="a > 0"):
        StepLengthModel(-0.1, 1.0)


@pytest.mark.parametrize(
    "D,v0,v_in,w_u,w_v",
    [(12.0, 3.0, 4.0, 1.0, 1.0), (7.3, 4.5, 3.2, 10.0, 0.5), (20.0, 2.0, 2.0, 0.3, 2.0)],
)
def test_unbounded_plan_is_the_minimum_of_eq15(D, v0, v_in, w_u, w_v):
    plan = plan_speeds(D, v0, u_h=1.5, v_in=v_in, model=MODEL, w_u=w_u, w_v=w_v)
    assert plan.speeds[-1] == v_in and len(plan.speeds) == plan.n
    x0 = np.full(plan.n - 1, v0)
    ref = minimize(
        objective, x0, args=(D, v0, 1.5, v_in, w_u, w_v), method="BFGS", options={"gtol": 1e-10}
    )
    assert plan.cost == pytest.approx(ref.fun, abs=1e-7)
    np.testing.assert_allclose(plan.speeds[:-1], ref.x, atol=1e-4)
    assert plan.u == pytest.approx(D - MODEL(plan.speeds).sum())


def test_held_steps_are_the_entry_speed_and_the_rest_minimize_eq15():
    D, v0, v_in, hold = 14.0, 3.0, 3.4, 3
    plan = plan_speeds(D, v0, u_h=1.5, v_in=v_in, model=MODEL, w_u=5.0, w_v=0.5, hold=hold)
    np.testing.assert_array_equal(plan.speeds[-hold:], v_in)
    m = plan.n - hold

    def held(x):
        return objective(np.append(x, np.full(hold - 1, v_in)), D, v0, 1.5, v_in, 5.0, 0.5)

    ref = minimize(held, np.full(m, v0), method="BFGS", options={"gtol": 1e-10})
    assert plan.cost == pytest.approx(ref.fun, abs=1e-7)
    np.testing.assert_allclose(plan.speeds[:m], ref.x, atol=1e-4)
    # more held steps than planned: every step at v_in
    short = plan_speeds(D, v0, u_h=1.5, v_in=v_in, model=MODEL, n=2, hold=5)
    np.testing.assert_array_equal(short.speeds, [v_in, v_in])
    with pytest.raises(ValueError, match="hold must be at least 1"):
        plan_speeds(D, v0, u_h=1.5, v_in=v_in, model=MODEL, hold=0)


def test_exact_distance_at_constant_speed_needs_no_change():
    v = 3.5
    D = 1.5 + 10 * float(MODEL(v))
    plan = plan_speeds(D, v, u_h=1.5, v_in=v, model=MODEL)
    assert plan.n == 10
    np.testing.assert_allclose(plan.speeds, v, atol=1e-9)
    assert plan.u == pytest.approx(1.5) and plan.cost == pytest.approx(0.0, abs=1e-12)


def test_bounds_hold_and_match_a_bounded_minimizer():
    D, v0, v_in, bounds = 9.0, 3.0, 4.0, (2.5, 4.2)
    plan = plan_speeds(D, v0, u_h=1.5, v_in=v_in, model=MODEL, w_u=50.0, n=12, bounds=bounds)
    assert (plan.speeds >= bounds[0] - 1e-9).all() and (plan.speeds <= bounds[1] + 1e-9).all()
    free = plan_speeds(D, v0, u_h=1.5, v_in=v_in, model=MODEL, w_u=50.0, n=12)
    assert free.speeds.min() < bounds[0]  # the bounds are active here
    ref = minimize(
        objective,
        np.full(11, 3.0),
        args=(D, v0, 1.5, v_in, 50.0, 1.0),
        bounds=[bounds] * 11,
        method="L-BFGS-B",
        options={"ftol": 1e-14, "gtol": 1e-10},
    )
    assert plan.cost == pytest.approx(ref.fun, rel=1e-5, abs=1e-8)
    with pytest.raises(ValueError, match="outside the speed bounds"):
        plan_speeds(D, v0, u_h=1.5, v_in=5.0, model=MODEL, bounds=bounds)


def test_replanning_every_step_arrives_at_u_h_with_v_in():
    """A kinematic runner that reaches each planned speed only partly, replanned every step."""
    rng = np.random.default_rng(4)
    D, v, u_h, v_in = 40.0, 2.5, 1.6, 4.0
    steps = 0
    while True:
        plan = plan_speeds(D, v, u_h=u_h, v_in=v_in, model=MODEL, w_u=20.0, bounds=(2.0, 5.0))
        if plan.n == 1:
            break
        v = v + 0.7 * (plan.speeds[0] - v) + rng.normal(0, 0.05)  # lag and noise
        D -= float(MODEL(v))
        steps += 1
    D -= float(MODEL(v_in))
    assert steps > 20
    assert abs(D - u_h) < 0.15
    assert abs(v - v_in) < 0.2


def test_one_step_left_is_the_entry_speed():
    plan = plan_speeds(2.5, 3.0, u_h=1.5, v_in=3.6, model=MODEL, w_u=2.0, w_v=0.5, n=1)
    np.testing.assert_array_equal(plan.speeds, [3.6])
    expected = 2.0 * (2.5 - float(MODEL(3.6)) - 1.5) ** 2 + 0.5 * 0.6**2
    assert plan.cost == pytest.approx(expected)


def test_step_estimate():
    assert estimate_steps(1.0, 1.5, 3.0, 3.0, MODEL) == 1
    assert estimate_steps(1.5 + 20 * 0.87, 1.5, 3.5, 3.5, MODEL) == 20


def test_direction_tracking_lines_up_a_perpendicular_approach():
    """A kinematic runner, 3 m off the line and 30° off its heading, the wrong way, replanned per step."""
    from terrain_runner.plan import ApproachLine, turn_for_step

    line = ApproachLine(point=(30.0, 1.0), heading=np.deg2rad(10.0))
    p, psi = np.array([0.0, -2.0]), np.deg2rad(40.0)
    max_turn = np.deg2rad(8.0)
    turns = []
    while line.offset(p)[0] < -0.5:
        phi = turn_for_step(p, psi, line, max_turn=max_turn)
        turns.append(phi)
        psi += phi
        p = p + float(MODEL(3.5)) * np.array([np.cos(psi), np.sin(psi)])
    assert max(abs(t) for t in turns) <= max_turn + 1e-12
    assert abs(line.offset(p)[1]) < 0.1
    assert abs(np.rad2deg(psi - line.heading)) < 2.0
    assert turns[0] == pytest.approx(-max_turn)  # far off: turns as hard as it may


def test_direction_tracking_rejects_bad_limits():
    from terrain_runner.plan import ApproachLine, turn_for_step

    with pytest.raises(ValueError, match="lookahead"):
        turn_for_step((0, 0), 0.0, ApproachLine((5.0, 0.0), 0.0), max_turn=0.1, lookahead=0)


def test_plan_on_stance_looks_both_ways_for_the_right_parity():
    """At the lower speed bound the run cannot shorten its steps: when n0 steps
    overshoot the spot, the plan must take two fewer, faster steps."""
    strides = StepLengthModel(0.25, 0.55)  # about the stride run family's fit
    v, bounds, u_h = 3.0, (3.0, 4.5), 1.5
    n0 = 10
    D = u_h + n0 * float(strides(v)) - 0.6  # n0 steps at 3.0 m/s end 0.6 m too close
    assert estimate_steps(D, u_h, v, v, strides) == n0
    kw = dict(u_h=u_h, v_in=v, model=strides, bounds=bounds, w_u=1.0, w_v=0.2)

    def even(n):
        return n % 2 == 0

    plan = plan_on_stance(D, v, admits=even, **kw)
    assert plan.n == n0 - 2 and plan.speeds.max() > v + 0.5
    assert abs(plan.u - u_h) < 0.2
    # the candidates of the old window (n0 - 1 ... n0 + 2) keep n0 and miss by 0.6 m
    narrow = min((plan_speeds(D, v, n=n, **kw) for n in (n0, n0 + 2)), key=lambda p: p.cost)
    assert narrow.n == n0 and narrow.u < u_h - 0.5
    assert plan_on_stance(D, v, admits=lambda n: False, **kw) is None
