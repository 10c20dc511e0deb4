"""rrr_trajectory core: start-up segment, circle, writing task, plan (docs/method.md §3.1-§3.3).

Expected values come from the formulas (docs/method.md, the docstrings), never from a previous run.
"""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

import rrr_kinematics as rk
from rrr_trajectory import (Circle, JointMove, Limits, Line, Plan, TrajectoryError, Writing,
                            default_config_path, load_config, make_plan, text_strokes)
from rrr_trajectory.profiles import cycloidal, quintic

from rrr_common.protocol import Ts  # noqa: E402
TWO_PI = 2.0 * math.pi


def central_diff(f, t, h):
    """(f(t+h) - f(t-h)) / 2h for a vectorised f returning (N, 9)."""
    return (f(t + h) - f(t - h)) / (2.0 * h)


def angular_momentum_y(X, A):
    """y-component of (p - c) x pd about the circle centre c = (0, y_c, A)."""
    return (X[:, 2] - A) * X[:, 3] - X[:, 0] * X[:, 5]


# ----------------------------------------------------------------------------- profiles
@pytest.mark.parametrize("law", [cycloidal, quintic])
def test_rest_to_rest_laws_end_at_rest_and_derivatives_match(law):
    assert law(0.0) == (0.0, 0.0, 0.0)
    assert law(1.0) == (1.0, 0.0, 0.0)
    for tau in np.linspace(0.01, 0.99, 50):
        h = 1e-6
        s_p, sd_p, _ = law(tau + h)
        s_m, sd_m, _ = law(tau - h)
        _, sd, sdd = law(tau)
        assert sd == pytest.approx((s_p - s_m) / (2 * h), abs=1e-8)
        assert sdd == pytest.approx((sd_p - sd_m) / (2 * h), abs=1e-6)
    # the cycloidal law is docs/method.md §3.1's x(t) = x00 + λ (t − sin(wt)/w), w = 2π/T, λ = Δ/T
    T, d = 1.0, 0.3
    for t in (0.1, 0.37, 0.8):
        assert d * cycloidal(t / T)[0] == pytest.approx(d / T * (t - math.sin(TWO_PI / T * t) / (TWO_PI / T)),
                                                        abs=1e-15)


# ----------------------------------------------------------------------------- circle
def test_circle_one_turn_per_tf_back_at_start_at_rest():
    c = Circle(r=0.1, tf=2.0, k=0.2, A=0.5, y_c=-0.45, n_circles=3, direction="ccw")
    assert c.duration == pytest.approx(6.0)
    for f in range(1, 4):
        ph, phd, phdd = c.phase(f * c.tf)
        assert ph == pytest.approx(TWO_PI * f, abs=1e-12)
        assert phd == pytest.approx(0.0, abs=1e-12)
        X = c.sample(f * c.tf)
        np.testing.assert_allclose(X[:3], c.start, atol=1e-12)
        np.testing.assert_allclose(X[3:6], 0.0, atol=1e-12)
    np.testing.assert_allclose(c.sample(0.0)[:6], [*c.start, 0, 0, 0], atol=1e-15)
    assert c.start == (0.1, -0.45, 0.5)


@pytest.mark.parametrize("r,tf,k", [(0.1, 2.0, 0.2), (0.05, 1.3, 0.5), (0.2, 3.0, 0.05)])
def test_circle_peak_speed_is_V(r, tf, k):
    c = Circle(r=r, tf=tf, k=k, A=0.5, y_c=-0.45)
    V = TWO_PI * r / (tf * (1.0 - k))
    assert c.V == pytest.approx(V, rel=1e-15)
    t = np.linspace(0.0, c.duration, 20001)
    speed = np.linalg.norm(c.evaluate(t)[:, 3:6], axis=1)
    assert speed.max() == pytest.approx(V, abs=1e-9)
    assert speed.max() <= V * (1 + 1e-12)
    # constant speed V throughout the middle phase, radius r everywhere
    mid = (t > k * tf + 1e-9) & (t < (1 - k) * tf - 1e-9)
    np.testing.assert_allclose(speed[mid], V, atol=1e-12)
    X = c.evaluate(t)
    np.testing.assert_allclose(np.hypot(X[:, 0], X[:, 2] - 0.5), r, atol=1e-12)


@pytest.mark.parametrize("k", [0.2, 0.5, 0.1])
def test_circle_phase_continuous_at_switches_and_matches_spec(k):
    r, tf = 0.1, 2.0
    c = Circle(r=r, tf=tf, k=k)
    V = TWO_PI * r / (tf * (1 - k))
    c1, c2 = V / (k * tf * r), V / r
    eps = 1e-9
    for ts in (k * tf, (1 - k) * tf):
        a, b = c.phase(ts - eps), c.phase(ts + eps)
        assert abs(b[0] - a[0]) <= 2 * eps * c2 * (1 + 1e-6)       # φ continuous
        assert abs(b[1] - a[1]) <= 2 * eps * c1 * (1 + 1e-6)       # φ̇ continuous
    # the branches of docs/method.md §3.2
    for tau in np.linspace(0, k * tf, 7):
        assert c.phase(tau) == pytest.approx((c1 * tau ** 2 / 2, c1 * tau, c1), abs=1e-12)
    for tau in np.linspace(k * tf + 1e-6, (1 - k) * tf, 7) if k < 0.5 else []:
        assert c.phase(tau) == pytest.approx((c2 * tau - c2 * tf * k / 2, c2, 0.0), abs=1e-12)
    for tau in np.linspace((1 - k) * tf + 1e-6, tf, 7):
        ph, phd, phdd = c.phase(tau)
        assert phd == pytest.approx(c1 * (tf - tau), abs=1e-12)
        assert phdd == -c1
    assert c.phase(tf)[0] == pytest.approx(TWO_PI, abs=1e-12)


def test_circle_direction_cw_vs_ccw_angular_momentum():
    A = 0.5
    t = np.linspace(0.01, 5.99, 3000)
    ccw = Circle(A=A, n_circles=3, direction="ccw").evaluate(t)
    cw = Circle(A=A, n_circles=3, direction="cw").evaluate(t)
    Lccw, Lcw = angular_momentum_y(ccw, A), angular_momentum_y(cw, A)
    assert np.all(Lccw < 0) and np.all(Lcw > 0)     # L_y = −r² φ̇ for ccw
    np.testing.assert_allclose(Lcw, -Lccw, atol=1e-12)
    # cw mirrors z about the centre, keeps x
    np.testing.assert_allclose(cw[:, 0], ccw[:, 0], atol=1e-12)
    np.testing.assert_allclose(cw[:, 2] - A, -(ccw[:, 2] - A), atol=1e-12)


def test_circle_alternate_switches_after_each_circle():
    A, tf, n = 0.5, 2.0, 4
    c = Circle(A=A, tf=tf, n_circles=n, direction="alternate")
    for f in range(n):
        t = np.linspace(f * tf + 0.01, (f + 1) * tf - 0.01, 500)
        L = angular_momentum_y(c.evaluate(t), A)
        assert np.all(L < 0) if f % 2 == 0 else np.all(L > 0), f"circle {f}"
        X = c.sample(f * tf)  # at rest at the start point between circles
        np.testing.assert_allclose(X[:6], [*c.start, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(c.sample(n * tf)[:6], [*c.start, 0, 0, 0], atol=1e-12)


@pytest.mark.parametrize("direction", ["ccw", "cw", "alternate"])
def test_circle_derivatives_match_numerical_and_sample_equals_evaluate(direction):
    c = Circle(r=0.1, tf=2.0, k=0.2, n_circles=3, direction=direction)
    t = np.linspace(0.0, c.duration, 6001)
    E = c.evaluate(t)
    S = np.array([c.sample(x) for x in t])
    np.testing.assert_allclose(S, E, rtol=0, atol=1e-12)
    h = 1e-6
    tt = t[1:-1]
    switches = np.concatenate([f * c.tf + np.array([0, c.k * c.tf, (1 - c.k) * c.tf])
                               for f in range(c.n_circles + 1)])
    ok = np.min(np.abs(tt[:, None] - switches[None, :]), axis=1) > 2 * h  # φ̈ jumps there
    D = central_diff(c.evaluate, tt[ok], h)
    Eo = c.evaluate(tt[ok])
    np.testing.assert_allclose(D[:, 0:3], Eo[:, 3:6], atol=1e-7)
    np.testing.assert_allclose(D[:, 3:6], Eo[:, 6:9], atol=1e-6)


@pytest.mark.parametrize("kw,name", [({"r": 0.0}, "circle.r"), ({"r": -0.1}, "circle.r"),
                                     ({"tf": 0}, "circle.tf"), ({"k": 0.0}, "circle.k"),
                                     ({"k": 0.6}, "circle.k"), ({"k": "a"}, "circle.k"),
                                     ({"A": float("nan")}, "circle.A"),
                                     ({"n_circles": 0}, "circle.n_circles"),
                                     ({"n_circles": 2.5}, "circle.n_circles"),
                                     ({"direction": "up"}, "circle.direction")])
def test_circle_bad_parameters_name_the_parameter(kw, name):
    with pytest.raises(TrajectoryError, match=name.replace(".", r"\.")):
        Circle(**kw)


# ----------------------------------------------------------------------------- writing
def _writing(**kw):
    kw.setdefault("y_c", -0.45)
    return Writing(**kw)


def _jerk_bound(w: Writing) -> float:
    """Bound on |d pdd/dt| from the time law: pdd = p'' u̇² + p' ü with u = L s(t/T), so
    jerk = p''' u̇³ + 3 p'' u̇ ü + p' u⃛ and |ṡ| ≤ 2, |s̈| ≤ 2π, |s⃛| ≤ 4π² (cycloidal, per τ).
    p', p'', p''' of each curve are those of the natural cubic spline through its vertices
    versus chord length (as documented), recomputed here."""
    J = 0.0
    for pc in w.pieces:
        L, T, P = pc["length"], pc["duration"], pc["points"]
        if pc["kind"] == "line":
            d1, d2, d3 = 1.0, 0.0, 0.0
        else:
            u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
            cs = CubicSpline(u, P, bc_type="natural")
            uu = np.linspace(0, u[-1], 4001)
            d1, d2, d3 = (np.linalg.norm(cs(uu, m), axis=1).max() for m in (1, 2, 3))
        J = max(J, (8 * L ** 3 * d3 + 12 * math.pi * L ** 2 * d2 + 4 * math.pi ** 2 * L * d1) / T ** 3)
    return J


@pytest.fixture(scope="module")
def rrr():
    return _writing()


@pytest.mark.parametrize("text", ["RRR", "Hello 42"])
def test_writing_continuous_within_limits(text):
    w = _writing(text=text)
    t = np.arange(0.0, w.duration + Ts, Ts)
    X = w.evaluate(t)
    dp = np.linalg.norm(np.diff(X[:, 0:3], axis=0), axis=1).max()
    dpd = np.linalg.norm(np.diff(X[:, 3:6], axis=0), axis=1).max()
    dpdd = np.linalg.norm(np.diff(X[:, 6:9], axis=0), axis=1).max()
    assert dp <= w.v_max * Ts * (1 + 1e-9)
    assert dpd <= w.a_max * Ts * (1 + 1e-9)
    assert dpdd <= _jerk_bound(w) * Ts * (1 + 1e-9)
    # a jump would not shrink with the step: the largest step must scale with it
    t10 = np.arange(0.0, w.duration, Ts / 10)
    X10 = w.evaluate(t10)
    for cols, step in ((slice(0, 3), dp), (slice(3, 6), dpd), (slice(6, 9), dpdd)):
        step10 = np.linalg.norm(np.diff(X10[:, cols], axis=0), axis=1).max()
        assert step10 < 0.2 * step
    # limits, also between the 1 kHz samples
    for Y in (X, X10):
        assert np.linalg.norm(Y[:, 3:6], axis=1).max() <= w.v_max * (1 + 1e-9)
        assert np.linalg.norm(Y[:, 6:9], axis=1).max() <= w.a_max * (1 + 1e-9)
    # in the plane
    np.testing.assert_array_equal(X[:, 1], w.y_c)
    np.testing.assert_array_equal(X[:, [4, 7]], 0.0)


@pytest.mark.parametrize("text", ["RRR", "Hello 42"])
def test_writing_starts_and_ends_at_rest_at_the_same_point(text):
    w = _writing(text=text)
    a, b = w.sample(0.0), w.sample(w.duration)
    np.testing.assert_array_equal(a[:3], b[:3])
    np.testing.assert_array_equal(a[3:], 0.0)
    np.testing.assert_array_equal(b[3:], 0.0)
    np.testing.assert_allclose(a[:3], w.start, atol=0)
    # the start is the first point of the text's first stroke
    strokes, base, cap = text_strokes(text, w.font)
    pts = np.concatenate(strokes)
    x0 = w.x_c + (strokes[0][0, 0] - (pts[:, 0].min() + pts[:, 0].max()) / 2) * w.scale
    z0 = w.z_c + (strokes[0][0, 1] - (base + cap) / 2) * w.scale
    assert a[0] == pytest.approx(x0, abs=1e-12) and a[2] == pytest.approx(z0, abs=1e-12)


def test_writing_stops_at_every_piece_boundary_through_the_vertices(rrr):
    for pc in rrr.pieces:
        for t, P in ((pc["t0"], pc["points"][0]), (pc["t0"] + pc["duration"], pc["points"][-1])):
            X = rrr.sample(t)
            np.testing.assert_allclose(X[[0, 2]], P + [rrr.x_c, rrr.z_c], atol=1e-12)
            np.testing.assert_allclose(X[3:], 0.0, atol=1e-9)
        if pc["kind"] == "curve":  # the spline interpolates every vertex of the run
            P = pc["points"]
            u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
            # invert u(t) = L s(τ) for each vertex by bisection on τ
            for ui, Pi in zip(u[1:-1], P[1:-1]):
                lo, hi = 0.0, 1.0
                for _ in range(60):
                    mid = (lo + hi) / 2
                    lo, hi = (mid, hi) if pc["length"] * cycloidal(mid)[0] < ui else (lo, mid)
                X = rrr.sample(pc["t0"] + lo * pc["duration"])
                np.testing.assert_allclose(X[[0, 2]], Pi + [rrr.x_c, rrr.z_c], atol=1e-9)


def test_writing_line_pieces_are_time_optimal_for_the_limits(rrr):
    lines = [pc for pc in rrr.pieces if pc["kind"] == "line"]
    assert lines
    for pc in lines:
        L, T = pc["length"], pc["duration"]
        # the cycloidal law's peaks: speed 2L/T, acceleration 2πL/T²; one of them is at its limit
        use = max(2 * L / T / rrr.v_max, TWO_PI * L / T ** 2 / rrr.a_max)
        assert use == pytest.approx(1.0, rel=1e-12)


def test_writing_derivatives_match_numerical(rrr):
    t = np.random.default_rng(0).uniform(1e-4, rrr.duration - 1e-4, 4000)
    h = 1e-6
    D = central_diff(rrr.evaluate, t, h)
    E = rrr.evaluate(t)
    np.testing.assert_allclose(D[:, 0:3], E[:, 3:6], atol=1e-6)
    np.testing.assert_allclose(D[:, 3:6], E[:, 6:9], atol=1e-4)


@pytest.mark.parametrize("text", ["RRR", "Hello 42", "TU/e"])
def test_writing_sample_equals_evaluate(text):
    w = _writing(text=text)
    t = np.concatenate([np.linspace(-0.1, w.duration + 0.1, 5001),
                        [p["t0"] for p in w.pieces]])
    np.testing.assert_allclose(np.array([w.sample(x) for x in t]), w.evaluate(t), rtol=0, atol=1e-12)


@pytest.mark.parametrize("text,width,x_c", [("RRR", 0.6, 0.0), ("Hello 42", 0.5, 0.05)])
def test_writing_text_width_as_configured(text, width, x_c):
    w = _writing(text=text, width=width, x_c=x_c)
    V = np.concatenate([pc["points"] for pc in w.pieces if pc["pen"] == "down"])
    assert V[:, 0].max() - V[:, 0].min() == pytest.approx(width, abs=1e-12)
    assert (V[:, 0].max() + V[:, 0].min()) / 2 + w.x_c == pytest.approx(x_c, abs=1e-12)
    # the drawn path: splines may bulge past a vertex, but by much less than 1 %
    X = w.evaluate(np.arange(0.0, w.duration, Ts))
    assert X[:, 0].max() - X[:, 0].min() == pytest.approx(width, rel=1e-2)
    # the scale is the font's: uniform in x and z
    strokes, _, _ = text_strokes(text, w.font)
    pts = np.concatenate(strokes)
    assert w.scale == pytest.approx(width / (pts[:, 0].max() - pts[:, 0].min()), rel=1e-15)


def test_writing_corner_stops_and_smooth_curves():
    # "4" has one stroke with a sharp corner: the tip must stop there (a piece starts at it)
    w = _writing(text="4")
    strokes, base, cap = text_strokes("4")
    pts = np.concatenate(strokes)
    mid = np.array([(pts[:, 0].min() + pts[:, 0].max()) / 2, (base + cap) / 2])
    s = strokes[0]
    d = np.diff(s, axis=0)
    cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
    turn = np.arctan2(np.abs(cross), np.sum(d[:-1] * d[1:], axis=1))
    corners = [(s[i + 1] - mid) * w.scale for i in np.flatnonzero(turn > w.corner_angle)]
    assert corners
    starts = [pc["points"][0] for pc in w.pieces if pc["pen"] == "down"]
    for c in corners:
        assert any(np.allclose(c, p, atol=1e-12) for p in starts), f"no stop at corner {c}"
    # "O": every turn is below corner_angle: one smooth curve, no stop inside
    o = _writing(text="O")
    down = [pc for pc in o.pieces if pc["pen"] == "down"]
    assert len(down) == 1 and down[0]["kind"] == "curve"
    pc = down[0]
    t = np.linspace(pc["t0"] + 0.01 * pc["duration"], pc["t0"] + 0.99 * pc["duration"], 2000)
    assert np.linalg.norm(o.evaluate(t)[:, 3:6], axis=1).min() > 0.0


def test_writing_default_duration_in_spec_range():
    cfg = load_config()
    w = Writing(**cfg["writing"])
    assert 10.0 <= w.duration <= 12.5
    assert w.width == pytest.approx(0.6)


@pytest.mark.parametrize("text,ch", [("Grüße", "ü"), ("RR\nR", "\n"), ("€5", "€")])
def test_writing_unsupported_character_is_named(text, ch):
    with pytest.raises(TrajectoryError, match=repr(ch).replace("\\", "\\\\")) as e:
        _writing(text=text)
    assert f"index {text.index(ch)}" in str(e.value)


@pytest.mark.parametrize("kw,name", [({"text": ""}, "writing.text"), ({"text": "   "}, "writing.text"),
                                     ({"width": 0}, "writing.width"), ({"v_max": -1}, "writing.v_max"),
                                     ({"a_max": "x"}, "writing.a_max"),
                                     ({"font": "nofont"}, "writing.font"),
                                     ({"corner_angle": 4.0}, "writing.corner_angle"),
                                     ({"t_min": -1}, "writing.t_min")])
def test_writing_bad_parameters_name_the_parameter(kw, name):
    with pytest.raises(TrajectoryError, match=name.replace(".", r"\.")):
        _writing(**kw)


def test_writing_t_min_is_respected():
    w = _writing(t_min=0.4)
    assert min(pc["duration"] for pc in w.pieces) >= 0.4


# ----------------------------------------------------------------------------- start-up
@pytest.fixture(scope="module", params=["circle", "writing"])
def plan(request):
    return make_plan({"type": request.param})


def test_joint_move_from_home_to_q_start_at_rest(plan):
    home = rk.load_description().home
    np.testing.assert_array_equal(plan.q_home, home)
    a = plan.joint_move.sample(0.0)
    b = plan.joint_move.sample(plan.t_joint)
    np.testing.assert_array_equal(a[:3], home)
    np.testing.assert_array_equal(b[:3], plan.q_start)
    np.testing.assert_array_equal(a[3:], 0.0)
    np.testing.assert_array_equal(b[3:], 0.0)
    assert plan.t_joint == 0.5
    # the plan's joint reference is the joint move before t_joint
    np.testing.assert_array_equal(plan.sample_joint(0.0), a)
    # joint move derivatives
    jm = plan.joint_move
    t = np.linspace(0.01, 0.49, 100)
    D = central_diff(jm.evaluate, t, 1e-6)
    E = jm.evaluate(t)
    np.testing.assert_allclose(D[:, :3], E[:, 3:6], atol=1e-6)
    np.testing.assert_allclose(D[:, 3:6], E[:, 6:9], atol=1e-4)


def test_q_start_on_the_path_branch_near_the_path_start(plan):
    # elbow "down": sin q3 > 0, clear of the singularity; waist "front": rho > 0
    kin = rk.default_kinematics()
    q = plan.q_start
    assert math.sin(q[2]) >= plan.margins.min_sin_q3
    assert kin.a2 * math.cos(q[1]) + kin.a3 * math.cos(q[1] + q[2]) >= plan.margins.min_rho
    np.testing.assert_allclose(plan.p_start, plan.p_path + plan.start_offset, atol=1e-12)
    np.testing.assert_allclose(rk.forward(q), plan.p_start, atol=0)


def test_tip_held_during_joint_move_then_line_to_path_start(plan):
    t = np.linspace(0.0, plan.t_joint - 1e-9, 50)
    np.testing.assert_array_equal(plan.tip(t), np.tile(np.r_[plan.p_start, np.zeros(6)], (50, 1)))
    assert plan.line.duration == 1.0 and plan.t_path == 1.5
    a, b = plan.sample_tip(plan.t_joint), plan.sample_tip(plan.t_path - 1e-12)
    np.testing.assert_allclose(a, np.r_[plan.p_start, np.zeros(6)], atol=1e-15)
    np.testing.assert_allclose(b[:3], plan.p_path, atol=1e-12)
    np.testing.assert_allclose(b[3:], 0.0, atol=1e-9)
    X = plan.sample_tip(plan.t_path)
    np.testing.assert_allclose(X[:6], np.r_[plan.p_path, np.zeros(3)], atol=1e-15)
    if plan.name == "writing":  # the writing starts with zero acceleration too
        np.testing.assert_array_equal(X[6:], 0.0)
    else:  # the circle's trapezoidal speed profile starts with φ̈ = c1 (docs/method.md §3.2)
        c = plan.path
        np.testing.assert_allclose(X[6:], [0.0, 0.0, c.r * c.c1], atol=1e-12)
    # docs/method.md §3.1 formula along the line: p = p00 + λ (t − sin(wt)/w), w = 2π/T, λ = Δ/T
    T, w = 1.0, TWO_PI
    lam = (plan.p_path - plan.p_start) / T
    for tl in (0.1, 0.5, 0.77):
        X = plan.sample_tip(plan.t_joint + tl)
        np.testing.assert_allclose(X[:3], plan.p_start + lam * (tl - math.sin(w * tl) / w), atol=1e-15)
        np.testing.assert_allclose(X[3:6], lam * (1 - math.cos(w * tl)), atol=1e-14)
        np.testing.assert_allclose(X[6:9], lam * w * math.sin(w * tl), atol=1e-13)


def test_joint_reference_continuous_at_end_of_joint_move(plan):
    before = plan.joint_move.sample(plan.t_joint)
    after = plan.sample_joint(plan.t_joint)
    np.testing.assert_allclose(after, before, atol=1e-9)
    t = plan.times()
    Q = plan.joint_reference(t)
    # q continuous everywhere (q1 unwrapped): steps bounded by the joint speed limit
    assert np.all(np.abs(np.diff(Q[:, :3], axis=0)) <= np.array(plan.limits.qd_max) * Ts * 1.000001)


def test_q1_continuous_from_an_explicit_q_start_a_turn_away():
    # joints have unlimited range: a q_start one turn round joint 1 is a valid start, and the
    # IK after the joint move must continue from it, not jump back by 2π
    q = make_plan({"type": "circle"}, validate=False).q_start + [TWO_PI, 0.0, 0.0]
    plan = make_plan({"type": "circle", "startup": {"q_start": q.tolist(), "t_joint": 2.0}})
    t = plan.times()
    Q = plan.joint_reference(t)
    k = int(round(plan.t_joint / Ts))
    np.testing.assert_allclose(Q[k], np.r_[q, np.zeros(6)], atol=1e-9)
    assert np.abs(np.diff(Q[:, 0])).max() <= plan.limits.qd_max[0] * Ts
    assert Q[k:, 0].min() > math.pi
    np.testing.assert_allclose(plan.sample_joint(plan.duration), Q[-1], atol=1e-12)


@pytest.mark.parametrize("typ", ["circle", "writing"])
def test_waist_back_branch_shortest_joint_move_and_continuous(typ):
    # on the waist-back, elbow-down branch q2 of the IK lies past ±π from home's -π/2: the
    # derived q_start takes each joint's 2π multiple nearest home, the IK continues from it
    plan = make_plan({"type": typ, "ik": {"waist": "back"}, "startup": {"t_joint": 1.0}})
    assert np.all(np.abs(plan.q_start - plan.q_home) <= math.pi)
    t = plan.times()
    Q = plan.joint_reference(t)
    assert np.all(np.abs(np.diff(Q[:, :3], axis=0)) <= np.array(plan.limits.qd_max) * Ts)
    np.testing.assert_allclose(Q[int(round(plan.t_joint / Ts)), :3], plan.q_start, atol=1e-9)
    kin = rk.default_kinematics()
    rho = kin.a2 * np.cos(Q[:, 1]) + kin.a3 * np.cos(Q[:, 1] + Q[:, 2])
    assert np.all(rho[t >= plan.t_joint] < 0)  # waist "back": rho < 0
    np.testing.assert_allclose(rk.forward(Q[t >= plan.t_joint, :3]), plan.tip(t[t >= plan.t_joint])[:, :3],
                               atol=1e-12)
    ts = t[::7]
    np.testing.assert_allclose(np.array([plan.sample_joint(x) for x in ts]), Q[::7], rtol=0, atol=1e-12)


def test_explicit_q_start_wrong_branch_is_rejected():
    q = make_plan({"type": "circle"}, validate=False).q_start
    # the same tip with the elbow up: a different IK branch
    p = rk.forward(q)
    q_up = rk.inverse(p, elbow="up", waist="front")
    with pytest.raises(TrajectoryError, match=r"startup\.q_start"):
        make_plan({"type": "circle", "startup": {"q_start": q_up.tolist()}}, validate=False)
    plan = make_plan({"type": "circle", "startup": {"q_start": q.tolist()}})
    np.testing.assert_array_equal(plan.q_start, q)
    assert plan.start_offset is None


# ----------------------------------------------------------------------------- plan
def test_plan_sample_equals_evaluate(plan):
    t = plan.times()
    t = np.concatenate([t[::3], [plan.t_joint, plan.t_path, plan.duration]])
    t.sort()
    np.testing.assert_allclose(np.array([plan.sample_tip(x) for x in t]), plan.tip(t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array([plan.sample_joint(x) for x in t]), plan.joint_reference(t),
                               rtol=0, atol=1e-12)


def test_plan_joint_reference_is_the_ik_of_the_tip(plan):
    t = plan.times()
    t = t[t >= plan.t_joint][::50]
    Q = plan.joint_reference(t)
    X = plan.tip(t)
    np.testing.assert_allclose(rk.forward(Q[:, :3]), X[:, :3], atol=1e-12)
    J = rk.jacobian(Q[:, :3])
    np.testing.assert_allclose(np.einsum("nij,nj->ni", J, Q[:, 3:6]), X[:, 3:6], atol=1e-11)


def test_default_plans_validate_with_margin(plan):
    chk = plan.validate()
    assert chk.n_samples == math.ceil(plan.duration / Ts - 1e-9) + 1
    assert chk.pd_peak <= plan.limits.pd_max and chk.pdd_peak <= plan.limits.pdd_max
    assert all(a <= b for a, b in zip(chk.qd_peak, plan.limits.qd_max))
    assert chk.min_sin_q3 >= plan.margins.min_sin_q3
    assert chk.min_rho >= plan.margins.min_rho
    # start and end of the whole trial: the path's end is its start (repeatable trial)
    np.testing.assert_allclose(plan.sample_tip(plan.duration)[:3], plan.p_path, atol=1e-12)
    np.testing.assert_allclose(plan.sample_tip(plan.duration)[3:6], 0.0, atol=1e-12)


def _first_out_of_reach(plan, X, margin):
    kin = rk.default_kinematics()
    rho2 = X[:, 0] ** 2 + X[:, 1] ** 2 - kin.o ** 2
    R = np.sqrt(np.maximum(rho2, 0) + (X[:, 2] - kin.d1) ** 2)
    return R > kin.a2 + kin.a3 - margin


@pytest.mark.parametrize("r,offset", [(0.45, [-0.1, 0.0, 0.0]), (0.5, [-0.15, 0.0, 0.0])])
def test_validate_rejects_circle_leaving_the_workspace(r, offset):
    plan = make_plan({"type": "circle", "circle": {"r": r}, "startup": {"start_offset": offset}},
                     validate=False)
    with pytest.raises(rk.KinematicsError) as e:
        plan.validate()
    k = e.value.sample
    assert k is not None and f"sample {k}" in str(e.value) and f"t = {k * Ts:.3f} s" in str(e.value)
    assert e.value.t == pytest.approx(k * Ts)
    assert e.value.condition == "beyond_reach"
    bad = _first_out_of_reach(plan, plan.tip(plan.times()), plan.margins.reach)
    assert k == int(np.argmax(bad))      # the first offending sample, by the reach formula
    assert k * Ts >= plan.t_joint


def test_validate_rejects_circle_through_the_rmin_cylinder():
    cfg = {"type": "circle", "circle": {"r": 0.2, "y_c": 0.2, "A": 1.0, "direction": "cw"},
           "startup": {"start_offset": [0.05, 0.0, 0.0]}}
    o = rk.default_kinematics().o
    c = Circle(**{**load_config()["circle"], **cfg["circle"]})
    X = c.evaluate(np.linspace(0, c.duration, 4001))
    assert (X[:, 0] ** 2 + X[:, 1] ** 2).min() < o ** 2        # the circle does cross it
    for min_rho, conditions in ((0.05, {"axis_singular"}), (1e-4, {"inside_cylinder", "axis_singular"})):
        plan = make_plan({**cfg, "margins": {"min_rho": min_rho}}, validate=False)
        with pytest.raises(rk.KinematicsError) as e:
            plan.validate()
        k = e.value.sample
        assert e.value.condition in conditions
        assert f"sample {k}" in str(e.value) and "circle" in str(e.value)
        Xp = plan.tip(plan.times())
        rho2 = Xp[:, 0] ** 2 + Xp[:, 1] ** 2 - o ** 2
        assert k == int(np.argmax(rho2 < min_rho ** 2))
        assert k * Ts >= plan.t_path


def test_validate_rejects_tip_and_joint_limit_violations():
    with pytest.raises(TrajectoryError, match=r"limits\.pd_max") as e:
        make_plan({"type": "writing", "writing": {"v_max": 1.2}, "limits": {"pd_max": 1.1}})
    assert e.value.sample is not None and f"sample {e.value.sample}" in str(e.value)
    assert e.value.t == pytest.approx(e.value.sample * Ts) and "writing" in str(e.value)
    with pytest.raises(TrajectoryError, match=r"limits\.pdd_max"):
        make_plan({"type": "circle", "limits": {"pdd_max": 1.0}})
    with pytest.raises(TrajectoryError, match=r"limits\.qd_max\[2\]") as e:
        make_plan({"type": "circle", "limits": {"qd_max": [10.0, 10.0, 2.0]}})
    assert "joint move" in str(e.value)


def test_make_plan_config_errors_name_the_key():
    with pytest.raises(TrajectoryError, match=r"circle\.radius"):
        make_plan({"type": "circle", "circle": {"radius": 0.1}})
    with pytest.raises(TrajectoryError, match="'colour'"):
        make_plan({"colour": "red"})
    with pytest.raises(TrajectoryError, match="type"):
        make_plan({"type": "square"})
    with pytest.raises(TrajectoryError, match=r"circle\.k"):
        make_plan({"type": "circle", "circle.k": 0.7})
    with pytest.raises(TrajectoryError, match=r"ik\.elbow"):
        make_plan({"type": "circle", "ik": {"elbow": "sideways"}})
    with pytest.raises(TrajectoryError, match=r"startup\.t_line"):
        make_plan({"type": "circle", "startup": {"t_line": 0}})
    with pytest.raises(TrajectoryError, match=r"limits\.qd_max"):
        make_plan({"type": "circle", "limits": {"qd_max": [1, 2]}})
    with pytest.raises(TrajectoryError, match="margins"):
        make_plan({"type": "circle", "margins": {"min_sin_q3": 2.0}})


def test_make_plan_accepts_dotted_ros_style_keys():
    plan = make_plan({"type": "circle", "circle.r": 0.12, "circle.direction": "alternate",
                      "startup.t_line": 1.0})
    assert plan.path.r == 0.12 and plan.path.direction == "alternate"
    assert plan.duration == pytest.approx(1.5 + 3 * 2.0)


def test_packaged_defaults():
    assert default_config_path().is_file()
    cfg = load_config()
    assert cfg["type"] in ("circle", "writing")
    assert cfg["startup"]["t_joint"] == 0.5 and cfg["startup"]["t_line"] == 1.0


def test_core_does_not_import_rclpy():
    code = ("import sys, rrr_trajectory, rrr_trajectory.plan, rrr_trajectory.writing; "
            "sys.exit(1 if 'rclpy' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_plan_class_api_without_config():
    c = Circle(r=0.08, y_c=-0.45, A=0.5)
    plan = Plan(c, limits=Limits())
    chk = plan.validate()
    assert chk.pd_peak == pytest.approx(max(c.V, plan.line.length * 2 / plan.line.duration), rel=1e-6)
    assert isinstance(JointMove((0, 0, 0), (1, 1, 1)).duration, float)
    assert Line((0, 0, 0), (1, 0, 0)).length == 1.0
