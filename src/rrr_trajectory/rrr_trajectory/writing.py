"""Writing task (docs/method.md §3.3): any text from a Hershey stroke font, written in the vertical
plane y = y_c with position, speed and acceleration continuous.

Layout: the glyph strokes of ``text`` in ``font`` (HersheyFonts; single-stroke fonts such as
"futural" or "rowmans") are scaled uniformly so that the ink (the strokes' bounding box in
x) is ``width`` m wide, centred at x = x_c; vertically the band between the font's base
line and cap line is centred at z = z_c (descenders go below it). The text reads along +x
with z up, i.e. correctly when the plane is seen looking along +y.

Geometry: the pen visits the strokes in text order. Pen-up moves (straight lines in the
plane; the robot draws in the air) join one stroke's end to the next stroke's start, and a
last pen-up move returns to the first point, so the trial starts and ends at the same
point. Each stroke is cut at its *corners* — vertices whose turn angle exceeds
``corner_angle`` [rad] — and the tip stops there and at every stroke end. Each piece
between two stops is a straight line (two points) or, for a run of gently turning vertices
(a Hershey curve), the C² natural cubic spline through its vertices, parametrised by the
cumulative chord length u ∈ [0, L].

Time law: every piece runs the cycloidal rest-to-rest law u(t) = L s(t/T),
s(τ) = τ − sin(2πτ)/(2π), which has zero speed and zero acceleration at both ends, so p,
pd and pdd are continuous across stops (pd = p'(u) u̇, pdd = p''(u) u̇² + p'(u) ü). Its
duration T is the smallest with |pd| ≤ v_max and |pdd| ≤ a_max (and T ≥ t_min): on a
line, peak speed 2L/T and peak acceleration 2πL/T² give T = max(2L/v_max,
√(2πL/a_max)); on a curve the peaks scale exactly as 1/T and 1/T² (the path is fixed),
so they are measured once at T = 1 on a dense grid and scaled the same way.
"""
from __future__ import annotations

import bisect
import math
from functools import lru_cache

import numpy as np

from .errors import TrajectoryError
from .checks import number as _number
from .profiles import cycloidal, cycloidal_v

FONTS_SINGLE_STROKE = ("futural", "rowmans", "futuram", "scripts", "greeks", "cyrillic")
_GRID = 4001          # τ grid for the peaks of a curved piece at T = 1
_SAFETY = 1.002       # margin on grid-measured peaks (the 1 kHz samples never exceed them)


@lru_cache(maxsize=8)
def _font(name: str):
    from HersheyFonts import HersheyFonts

    f = HersheyFonts()
    try:
        f.load_default_font(name)
    except ValueError:
        raise TrajectoryError(f"writing.font: unknown Hershey font {name!r}; "
                              f"single-stroke fonts: {FONTS_SINGLE_STROKE}") from None
    return f


def text_strokes(text: str, font: str = "futural") -> tuple[list[np.ndarray], float, float]:
    """The strokes of ``text`` in font units, x right and y *up* (Hershey's y points down):
    (strokes as (n, 2) arrays, y of the base line, y of the cap line). Raises
    TrajectoryError naming the first character the font does not have."""
    if not isinstance(text, str) or not text:
        raise TrajectoryError(f"writing.text must be a non-empty string, got {text!r}")
    f = _font(font)
    glyphs = f.all_glyphs
    for i, ch in enumerate(text):
        if ch not in glyphs:
            raise TrajectoryError(f"writing.text: character {ch!r} (U+{ord(ch):04X}) at index {i} "
                                  f"is not in font {font!r}")
    opts = f.render_options
    strokes = [np.array([(x, -y) for x, y in s], dtype=float) for s in f.strokes_for_text(text)]
    return strokes, -float(opts["base_line"]), -float(opts["cap_line"])


def _clean(stroke: np.ndarray) -> np.ndarray:
    """Drop repeated consecutive points."""
    keep = np.ones(len(stroke), dtype=bool)
    keep[1:] = np.any(np.diff(stroke, axis=0) != 0.0, axis=1)
    return stroke[keep]


def _split_at_corners(stroke: np.ndarray, corner_angle: float) -> list[np.ndarray]:
    """Cut a polyline at vertices whose turn angle exceeds corner_angle (runs share the corner)."""
    if len(stroke) < 3:
        return [stroke]
    d = np.diff(stroke, axis=0)
    cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
    dot = np.sum(d[:-1] * d[1:], axis=1)
    turn = np.arctan2(np.abs(cross), dot)
    cuts = [0] + [i + 1 for i in np.flatnonzero(turn > corner_angle)] + [len(stroke) - 1]
    return [stroke[a:b + 1] for a, b in zip(cuts[:-1], cuts[1:])]


class Writing:
    """The writing task as a tip path (``duration``, ``sample``, ``evaluate``); see the
    module docstring. Defaults are those of config/trajectory.yaml. ``pieces`` lists every
    piece between two stops as a dict: "kind" ("line"/"curve"), "pen" ("down"/"up"),
    "length" L [m] (chord length), "duration" T [s], "t0" start time [s], "points" its
    vertices (n, 2) in the plane relative to (x_c, z_c) [m]."""

    def __init__(self, text: str = "RRR", font: str = "futural", width: float = 0.6,
                 x_c: float = 0.0, y_c: float = -0.45, z_c: float = 0.5,
                 v_max: float = 1.0, a_max: float = 8.0, corner_angle: float = 1.0,
                 t_min: float = 0.0):
        if not isinstance(font, str):
            raise TrajectoryError(f"writing.font must be a font name, got {font!r}")
        self.text, self.font = text, font
        self.width = _number(width, "writing.width", positive=True)
        self.x_c = _number(x_c, "writing.x_c")
        self.y_c = _number(y_c, "writing.y_c")
        self.z_c = _number(z_c, "writing.z_c")
        self.v_max = _number(v_max, "writing.v_max", positive=True)
        self.a_max = _number(a_max, "writing.a_max", positive=True)
        self.corner_angle = _number(corner_angle, "writing.corner_angle")
        if not 0.0 <= self.corner_angle <= math.pi:
            raise TrajectoryError(f"writing.corner_angle must be in [0, pi] rad, got {corner_angle!r}")
        self.t_min = _number(t_min, "writing.t_min")
        if self.t_min < 0.0:
            raise TrajectoryError(f"writing.t_min must be >= 0 s, got {t_min!r}")

        raw, base, cap = text_strokes(text, font)
        pts = np.concatenate(raw) if raw else np.zeros((0, 2))
        if len(pts) == 0:
            raise TrajectoryError(f"writing.text {text!r} has no strokes to write")
        x_lo, x_hi = float(pts[:, 0].min()), float(pts[:, 0].max())
        if x_hi - x_lo <= 0.0:
            raise TrajectoryError(f"writing.text {text!r} has no horizontal extent to scale to "
                                  f"writing.width")
        self.scale = self.width / (x_hi - x_lo)  # m per font unit
        off = np.array([0.5 * (x_lo + x_hi), 0.5 * (base + cap)])
        self.strokes = [_clean((s - off) * self.scale) for s in raw]  # plane coords (X, Z) [m]
        self._build()

    # -- geometry and timing ----------------------------------------------------------
    def _build(self) -> None:
        pieces: list[tuple[str, str, np.ndarray]] = []
        start = self.strokes[0][0]
        cur = start
        for s in self.strokes:
            if np.any(s[0] != cur):
                pieces.append(("line", "up", np.array([cur, s[0]])))
            for run in _split_at_corners(s, self.corner_angle) if len(s) > 1 else []:
                pieces.append(("line" if len(run) == 2 else "curve", "down", run))
            cur = s[-1]
        if np.any(cur != start):
            pieces.append(("line", "up", np.array([cur, start])))

        knots: list[float] = []     # global arc parameter S at each interval start
        coef: list[np.ndarray] = []  # (4, 2) per interval: p = ((c0 du + c1) du + c2) du + c3
        self.pieces = []
        t0 = S0 = 0.0
        for kind, pen, run in pieces:
            chord = np.linalg.norm(np.diff(run, axis=0), axis=1)
            u = np.concatenate([[0.0], np.cumsum(chord)])
            L = float(u[-1])
            if kind == "line":
                c = np.zeros((1, 4, 2))
                c[0, 2] = (run[1] - run[0]) / L
                c[0, 3] = run[0]
                T = max(2.0 * L / self.v_max, math.sqrt(2.0 * math.pi * L / self.a_max))
            else:  # scipy.interpolate here, not at import: every node start would pay 0.8 s
                from scipy.interpolate import CubicSpline
                cs = CubicSpline(u, run, bc_type="natural")
                c = np.transpose(cs.c, (1, 0, 2))  # (n_int, 4, 2)
                tau = np.linspace(0.0, 1.0, _GRID)
                s, sd, sdd = cycloidal_v(tau)
                uu = L * s
                p1, p2 = cs(uu, 1), cs(uu, 2)
                v1 = np.linalg.norm(p1 * (L * sd)[:, None], axis=1).max()
                a1 = np.linalg.norm(p2 * ((L * sd) ** 2)[:, None] + p1 * (L * sdd)[:, None], axis=1).max()
                T = _SAFETY * max(v1 / self.v_max, math.sqrt(a1 / self.a_max))
            T = max(T, self.t_min)
            j0 = len(knots)
            knots.extend((S0 + u[:-1]).tolist())
            coef.extend(c)
            self.pieces.append({"kind": kind, "pen": pen, "length": L, "duration": T, "t0": t0,
                                "S0": S0, "j0": j0, "j1": len(knots) - 1, "points": run})
            t0 += T
            S0 += L
        self.duration = t0
        self.length = S0
        self.start = (self.x_c + float(start[0]), self.y_c, self.z_c + float(start[1]))
        # flat tables for the evaluators (lists for sample(), arrays for evaluate())
        self._t0 = [p["t0"] for p in self.pieces]
        self._T = [p["duration"] for p in self.pieces]
        self._L = [p["length"] for p in self.pieces]
        self._S0 = [p["S0"] for p in self.pieces]
        self._j = [(p["j0"], p["j1"]) for p in self.pieces]
        self._knots = knots
        self._coef = [tuple(map(tuple, c.tolist())) for c in coef]
        self._t0_a, self._T_a = np.array(self._t0), np.array(self._T)
        self._L_a, self._S0_a = np.array(self._L), np.array(self._S0)
        self._j0_a = np.array([j[0] for j in self._j])
        self._j1_a = np.array([j[1] for j in self._j])
        self._knots_a, self._coef_a = np.array(knots), np.array(coef)
        # exact end points (a piece ends exactly where the next starts; the trial ends at start)
        self._end = [(self.x_c + float(p["points"][-1][0]), self.z_c + float(p["points"][-1][1]))
                     for p in self.pieces]
        self._end_a = np.array(self._end)

    @property
    def end(self) -> tuple[float, float, float]:
        return self.start

    # -- evaluation -------------------------------------------------------------------
    def sample(self, t: float) -> np.ndarray:
        """Tip 9-vector at path time t (held at the start point outside [0, duration])."""
        i = bisect.bisect_right(self._t0, t) - 1
        if i < 0:
            i, t = 0, 0.0
        T, L = self._T[i], self._L[i]
        tau = (t - self._t0[i]) / T
        if tau >= 1.0:
            x, z = self._end[i]
            return np.array([x, self.y_c, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        s, sd, sdd = cycloidal(tau)
        u, ud, udd = L * s, L * sd / T, L * sdd / (T * T)
        S = self._S0[i] + u
        j0, j1 = self._j[i]
        j = min(max(bisect.bisect_right(self._knots, S, j0, j1 + 1) - 1, j0), j1)
        du = S - self._knots[j]
        (a0, a1), (b0, b1), (c0, c1), (d0, d1) = self._coef[j]
        X = ((a0 * du + b0) * du + c0) * du + d0
        Z = ((a1 * du + b1) * du + c1) * du + d1
        Xu = (3.0 * a0 * du + 2.0 * b0) * du + c0
        Zu = (3.0 * a1 * du + 2.0 * b1) * du + c1
        Xuu = 6.0 * a0 * du + 2.0 * b0
        Zuu = 6.0 * a1 * du + 2.0 * b1
        ud2 = ud * ud
        return np.array([self.x_c + X, self.y_c, self.z_c + Z,
                         Xu * ud, 0.0, Zu * ud,
                         Xuu * ud2 + Xu * udd, 0.0, Zuu * ud2 + Zu * udd])

    def evaluate(self, t) -> np.ndarray:
        """Tip 9-vectors (N, 9) at path times t (N,)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        i = np.searchsorted(self._t0_a, t, side="right") - 1
        t = np.where(i < 0, 0.0, t)
        i = np.maximum(i, 0)
        T, L = self._T_a[i], self._L_a[i]
        s, sd, sdd = cycloidal_v((t - self._t0_a[i]) / T)
        u, ud, udd = L * s, L * sd / T, L * sdd / (T * T)
        S = self._S0_a[i] + u
        j = np.searchsorted(self._knots_a, S, side="right") - 1
        j = np.clip(j, self._j0_a[i], self._j1_a[i])
        du = (S - self._knots_a[j])[:, None]
        c = self._coef_a[j]  # (N, 4, 2)
        P = ((c[:, 0] * du + c[:, 1]) * du + c[:, 2]) * du + c[:, 3]
        Pu = (3.0 * c[:, 0] * du + 2.0 * c[:, 1]) * du + c[:, 2]
        Puu = 6.0 * c[:, 0] * du + 2.0 * c[:, 1]
        out = np.zeros((t.size, 9))
        out[:, 0] = self.x_c + P[:, 0]
        out[:, 1] = self.y_c
        out[:, 2] = self.z_c + P[:, 1]
        out[:, [3, 5]] = Pu * ud[:, None]
        out[:, [6, 8]] = Puu * (ud * ud)[:, None] + Pu * udd[:, None]
        done = (t - self._t0_a[i]) >= T  # τ >= 1: exactly at the piece's end, at rest
        if done.any():
            out[done] = 0.0
            out[done, 0] = self._end_a[i[done], 0]
            out[done, 1] = self.y_c
            out[done, 2] = self._end_a[i[done], 1]
        return out
