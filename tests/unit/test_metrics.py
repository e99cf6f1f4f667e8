"""Metrics on signals whose values are worked out by hand (SPEC section 3)."""

import math

import numpy as np
import pytest
import torch

from valve_torchrl.plant.metrics import MetricsAccumulator, WearCounter, compute_metrics

H = 0.5


def f64(*rows):
    return torch.tensor(rows, dtype=torch.float64)


def test_error_integrals_by_hand():
    r = f64([10.0, 10.0, 10.0, 10.0])
    y = f64([0.0, 5.0, 12.0, 10.0])  # e = 10, 5, -2, 0 at t = 0, 0.5, 1.0, 1.5
    u = x = torch.zeros_like(r)
    m = compute_metrics(H, r, y, u, x, x0=torch.zeros(1), u0=torch.zeros(1))
    assert math.isclose(m["iae"].item(), (10 + 5 + 2 + 0) * H)
    assert math.isclose(m["ise"].item(), (100 + 25 + 4 + 0) * H)
    assert math.isclose(m["itae"].item(), (0 * 10 + 0.5 * 5 + 1.0 * 2 + 1.5 * 0) * H)
    # The last 10 % of 4 steps is one step: |e| = 0.
    assert m["ss_error"].item() == 0.0
    assert math.isnan(m["overshoot_pct"].item())  # not a step run


def test_valve_wear_by_hand():
    # x from rest at 5: 5 -> 5, 7, 7, 4, 4, 6 ; dx = 0, 2, 0, -3, 0, 2: travel 7, reversals 2
    x = f64([5.0, 7.0, 7.0, 4.0, 4.0, 6.0])
    u = f64([6.0, 8.0, 8.0, 3.0, 3.0, 6.0])  # |du| from rest at 5: 1 + 2 + 0 + 5 + 0 + 3 = 11
    r = y = torch.zeros_like(x)
    m = compute_metrics(H, r, y, u, x, x0=f64(5.0), u0=f64(5.0))
    assert m["valve_travel"].item() == 7.0
    assert m["valve_reversals"].item() == 2.0
    assert m["control_tv"].item() == 11.0


def test_step_metrics_by_hand():
    h = 1.0
    # Step 0 -> 100: y crosses 10 at t=1, 90 at t=3, peaks at 110 (10 % overshoot), and is last
    # outside the 2 % band (|y - 100| > 2) at t=5 (y = 97).
    y = f64([0.0, 10.0, 50.0, 90.0, 110.0, 97.0, 101.0, 100.0, 100.0, 100.0])
    r = torch.full_like(y, 100.0)
    z = torch.zeros_like(y)
    m = compute_metrics(h, r, y, z, z, torch.zeros(1), torch.zeros(1), step_from=f64(0.0), step_to=f64(100.0))
    assert math.isclose(m["overshoot_pct"].item(), 10.0)
    assert m["rise_time_s"].item() == 2.0
    assert m["settling_time_s"].item() == 5.0
    assert bool(m["settled"].item())


def test_downward_step_and_unsettled():
    y = f64([80.0, 60.0, 45.0, 38.0, 41.0, 36.0])  # 80 -> 40, never inside +-0.8 at the end
    r = torch.full_like(y, 40.0)
    z = torch.zeros_like(y)
    m = compute_metrics(1.0, r, y, z, z, torch.zeros(1), torch.zeros(1), step_from=f64(80.0), step_to=f64(40.0))
    assert math.isclose(m["overshoot_pct"].item(), 100 * 4 / 40)  # min 36 is 4 below 40
    assert not bool(m["settled"].item())
    assert m["settling_time_s"].item() == 6.0  # censored at the run length


@pytest.mark.parametrize("cut", [1, 3, 7])
def test_segments_give_the_same_metrics(cut):
    gen = torch.Generator().manual_seed(0)
    r, y, u = (torch.randn(2, 10, generator=gen, dtype=torch.float64) for _ in range(3))
    x = torch.round(torch.randn(2, 10, generator=gen, dtype=torch.float64))  # with repeats (dx = 0)
    x0 = u0 = torch.zeros(2, dtype=torch.float64)
    whole = compute_metrics(H, r, y, u, x, x0, u0, step_from=y[:, 0], step_to=r[:, -1])
    acc = MetricsAccumulator(H, 10, x0, u0, step_from=y[:, 0], step_to=r[:, -1])
    acc.update(r[:, :cut], y[:, :cut], u[:, :cut], x[:, :cut])
    acc.update(r[:, cut:], y[:, cut:], u[:, cut:], x[:, cut:])
    parts = acc.result()
    for k, v in whole.items():
        np.testing.assert_allclose(parts[k].numpy().astype(float), v.numpy().astype(float), rtol=1e-12, err_msg=k)


def test_wear_counter_per_step_by_hand():
    """The env's per-step form: the hand example of test_valve_wear_by_hand cut into steps of 2,
    each step's own counts, summing to the whole; reversals carried across the cuts."""
    x = f64([5.0, 7.0, 7.0, 4.0, 4.0, 6.0])
    u = f64([6.0, 8.0, 8.0, 3.0, 3.0, 6.0])
    wear = WearCounter(f64(5.0), f64(5.0))
    steps = [tuple(v.item() for v in wear.update(u[:, i:i + 2], x[:, i:i + 2])) for i in (0, 2, 4)]
    # (travel, reversals, |du|): dx = (0, 2), (0, -3), (0, 2); du = (1, 2), (0, -5), (0, 3)
    assert steps == [(2.0, 0.0, 3.0), (3.0, 1.0, 5.0), (2.0, 1.0, 3.0)]
    # A masked reset starts the masked runs afresh from rest (no carried sign, new rest state)
    wear = WearCounter(f64(0.0, 0.0), f64(0.0, 0.0))
    wear.update(f64([1.0], [1.0]), f64([1.0], [1.0]))
    wear.reset(f64(9.0, 9.0), f64(9.0, 9.0), mask=torch.tensor([False, True]))
    travel, rev, tv = wear.update(f64([0.0], [8.0]), f64([0.0], [8.0]))
    assert travel.tolist() == [1.0, 1.0] and rev.tolist() == [1.0, 0.0] and tv.tolist() == [1.0, 1.0]


def test_wear_counter_one_step_at_a_time_is_compute_metrics():
    """The one-column form (the env's step without input noise) against compute_metrics over a
    random trace with held stretches (dx = 0) between moves of either sign."""
    g = torch.Generator().manual_seed(5)
    B, N = 4, 400
    moves = torch.randint(-3, 4, (B, N), generator=g).double() * (torch.rand(B, N, generator=g) < 0.3)
    x = 50.0 + moves.cumsum(1)
    u = x + torch.randn(B, N, generator=g, dtype=torch.float64)
    x0, u0 = torch.full((B,), 50.0, dtype=torch.float64), torch.full((B,), 50.5, dtype=torch.float64)
    whole = compute_metrics(H, torch.zeros_like(x), torch.zeros_like(x), u, x, x0, u0)
    wear = WearCounter(x0, u0)
    steps = [wear.update(u[:, i:i + 1], x[:, i:i + 1]) for i in range(N)]
    travel, rev, tv = (torch.stack(parts, 1).sum(1) for parts in zip(*steps, strict=True))
    torch.testing.assert_close(travel, whole["valve_travel"].double(), rtol=1e-12, atol=0)
    torch.testing.assert_close(rev, whole["valve_reversals"].double(), rtol=0, atol=0)
    torch.testing.assert_close(tv, whole["control_tv"].double(), rtol=1e-12, atol=0)
    assert bool((whole["valve_reversals"] > 20).all())  # the trace does reverse, often
    # Hand case: dx = +2, 0, -3, 0, +2 from x0 = 5: two reversals, the held steps skipped
    wear = WearCounter(f64(5.0), f64(5.0))
    got = [wear.update(f64([[v]]).reshape(1, 1), f64([[v]]).reshape(1, 1))[1].item() for v in (7, 7, 4, 4, 6)]
    assert got == [0.0, 0.0, 1.0, 0.0, 1.0]
