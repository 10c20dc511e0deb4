"""The plant's fast paths equal its general paths bit for bit (rrr_sim.plant). No golden
numbers: each fast path is compared with the general code on the same state.

- friction: ``_friction_keep`` (one or two joints sticking, the classification holds) against
  ``_friction_active_set`` on random Delassus problems, and a whole run with the fast path
  against the same run without it;
- integration: the stage arithmetic on Python floats (``Plant._rk4`` / ``_heun``) against the
  same stages written with numpy's elementwise ops on the plant's own buffers.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

import rrr_sim.plant as plant_mod
from rrr_sim.plant import Plant, PlantConfig


def _bits(a) -> bytes:
    return np.asarray(a, dtype=float).tobytes()


def test_friction_keep_equals_active_set():
    rng = np.random.default_rng(5)
    kept = 0
    for _ in range(20000):
        A = rng.normal(size=(3, 3))
        Wm = 1e-3 * (A @ A.T + 0.1 * np.eye(3))  # h Minv[e, e]: symmetric positive definite
        W = tuple(tuple(r) for r in Wm.tolist())
        ms = tuple(rng.uniform(0.3, 2.0, 3).tolist())
        mk = tuple((np.array(ms) * rng.uniform(0.5, 1.0, 3)).tolist())
        f = rng.normal(0.0, 2e-3, 3)
        f[rng.random(3) < 0.1] = 0.0   # exactly at rest after the smooth step
        u = rng.normal(0.0, 0.05, 3)
        u[rng.random(3) < 0.3] = 0.0   # started from rest
        st = [bool(b) for b in rng.random(3) < 0.5]
        if sum(st) not in (1, 2):
            continue
        f, u = tuple(f.tolist()), tuple(u.tolist())
        lam = plant_mod._friction_keep(W, f, ms, mk, u, st)
        if lam is None:
            continue
        kept += 1
        ref, ref_st = plant_mod._friction_active_set(W, f, ms, mk, u, st)
        assert ref is not None and ref_st == st
        assert _bits(lam) == _bits(ref), (W, f, ms, mk, u, st)
    assert kept > 2000  # the fast path is exercised


def _torques(n: int, seed: int) -> np.ndarray:
    """Sticking phases, reversals and saturating pulses."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    tau = np.stack([4.0 * np.sin(2 * np.pi * 0.8 * t), 0.8 + 2.5 * np.sin(2 * np.pi * 1.1 * t),
                    0.4 * np.sin(2 * np.pi * 1.7 * t)], axis=1)
    tau += rng.normal(0.0, 0.3, tau.shape)
    tau[n // 3:n // 3 + 40] = [80.0, -40.0, 20.0]
    return tau


@pytest.mark.parametrize("over", [{}, {"integration": {"method": "heun", "substeps": 2}},
                                  {"effects": {"flexibility": False}}])
def test_run_with_friction_fast_path_equals_run_without(monkeypatch, over):
    cfg = PlantConfig.load().with_overrides(over)
    tau = _torques(1500, 3)
    fast = Plant(cfg, seed=1)
    ms_fast = [fast.step(t) for t in tau]
    monkeypatch.setattr(plant_mod, "_friction_keep", lambda *a: None)
    slow = Plant(cfg, seed=1)
    for k, (t, mf) in enumerate(zip(tau, ms_fast)):
        ms = slow.step(t)
        for name in ("q", "counts", "q_true", "qd_true", "q_link_true", "tau", "tip_true"):
            assert getattr(mf, name).tobytes() == getattr(ms, name).tobytes(), (k, name)
    assert fast._X.tobytes() == slow._X.tobytes()


def _smooth_numpy(p: Plant, h: float, method: str) -> np.ndarray:
    """One smooth step of the plant written with numpy ops on its buffers (the stage rules
    of Plant._rk4 / _heun: Xs = X + c K, Q = G Xs (+ cogging), K = [vs, aba]); returns X."""
    X, Xs, tmp, G, Q, K = p._X, p._Xs, p._tmp, p._G, p._Q, p._K
    nv, n2 = p._nv, 2 * p._nv

    def stage(i, Y):
        np.matmul(G, Y, out=Q)
        if p._cogging:
            y = Y.tolist()
            for e, harmonics in p._cog_j:
                s = 0.0
                for n, a, ph in harmonics:
                    s += a * math.sin(n * y[e] + ph)
                Q[e] += s
        np.copyto(K[i, nv:n2], pin.aba(p._model, p._data, Y[:nv], Y[nv:n2], Q))
        np.copyto(K[i, :nv], Y[nv:n2])

    cs, w = ((0.5 * h, 0.5 * h, h), p._rk4_w) if method == "rk4" else ((h,), p._heun_w)
    stage(0, X)
    for i, c in enumerate(cs):
        np.multiply(K[i], c, out=tmp)
        np.add(X, tmp, out=Xs)
        stage(i + 1, Xs)
    np.dot(w, K, out=tmp)
    np.add(X, tmp, out=X)
    return X.copy()


@pytest.mark.parametrize("method", ["rk4", "heun"])
@pytest.mark.parametrize("over", [{}, {"effects": {"flexibility": False, "cogging": False}}])
def test_float_stages_equal_numpy_stages(method, over):
    cfg = PlantConfig.load().with_overrides({"integration": {"method": method}, **over})
    rng = np.random.default_rng(11)
    a, b = Plant(cfg, seed=2), Plant(cfg, seed=2)
    for _ in range(300):
        X0 = a._X.copy()
        X0[:2 * a._nv] += rng.normal(0.0, [0.05] * a._nv + [1.0] * a._nv)
        tau = rng.normal(0.0, 5.0, 3)
        for p in (a, b):
            p._X[:] = X0
            p._K[:] = 0.0
            p._G[list(p._enc), -1] = tau
        x = a._rk4(a._h, X0[:-1].tolist()) if method == "rk4" else a._heun(a._h, X0[:-1].tolist())
        ref = _smooth_numpy(b, b._h, method)
        assert a._X.tobytes() == ref.tobytes()
        assert _bits(x) == ref[:-1].tobytes()
        assert a._K.tobytes() == b._K.tobytes()
