"""The optimizer factory and the two finite-value guards (per step, and deferred to once per update)."""

from __future__ import annotations

import copy

import pytest
import torch

from hybridnav.training.optim import DivergedError, deferred_step, guarded_step, make_optimizer, raise_if_bad


def _net(seed=0):
    torch.manual_seed(seed)
    return torch.nn.Sequential(torch.nn.Linear(12, 8), torch.nn.ReLU(), torch.nn.Linear(8, 3))


def _loss(net, x, scale=1.0):
    return {"loss/a": net(x).pow(2).mean() * scale, "loss/b": net(x).sum() * 0.01}


def test_fused_adam_follows_the_reference_adam():
    a, b = _net(), _net()
    fused = make_optimizer("adam", a.parameters(), 1e-2)
    assert fused.defaults["fused"] is True
    ref = torch.optim.Adam(b.parameters(), lr=1e-2)
    x = torch.randn(32, 12)
    for _ in range(5):
        for net, opt in ((a, fused), (b, ref)):
            opt.zero_grad()
            sum(_loss(net, x).values()).backward()
            opt.step()
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        torch.testing.assert_close(pa, pb, rtol=1e-5, atol=1e-6)


def test_a_finite_deferred_step_is_the_guarded_step():
    a = _net()
    b = copy.deepcopy(a)
    oa, ob = make_optimizer("adam", a.parameters(), 1e-2), make_optimizer("adam", b.parameters(), 1e-2)
    x = torch.randn(32, 12)
    for _ in range(3):
        guarded_step(oa, _loss(a, x), list(a.parameters()), 0.5)
        ok = deferred_step(ob, _loss(b, x), list(b.parameters()), 0.5)
        assert ok.dtype == torch.bool and bool(ok)
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        torch.testing.assert_close(pa, pb)


def test_a_bad_deferred_step_keeps_parameters_finite_and_is_raised_once():
    net = _net()
    opt = make_optimizer("adam", net.parameters(), 1e-2)
    params = list(net.parameters())
    x = torch.randn(32, 12)
    flags, terms = [], {}
    for scale in (1.0, float("inf"), 1.0):  # the middle step's loss and gradients are not finite
        step = _loss(net, x, scale)
        flags.append(deferred_step(opt, step, params, 0.5))
        for k, v in step.items():
            terms.setdefault(k, []).append(v.detach())
    assert [bool(f) for f in flags] == [True, False, True]
    assert all(torch.isfinite(p).all() for p in params)
    with pytest.raises(DivergedError, match="loss term 'loss/a' became inf"):
        raise_if_bad(flags, terms)
    raise_if_bad(flags[:1], {k: v[:1] for k, v in terms.items()})  # all good: no error


def test_guarded_step_raises_before_the_step():
    net = _net()
    before = [p.detach().clone() for p in net.parameters()]
    opt = make_optimizer("rmsprop", net.parameters(), 1e-2)
    with pytest.raises(DivergedError, match="loss/a"):
        guarded_step(opt, _loss(net, torch.randn(4, 12), float("nan")), list(net.parameters()), 0.5)
    for p, q in zip(net.parameters(), before, strict=True):
        assert torch.equal(p, q)
