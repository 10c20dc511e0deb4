"""The robustness filter Q and its automatic design (docs/frf.md). ROS-free.

Q = a Butterworth low-pass of order ``order`` (4) times optional notches, each applied
forward and backward (scipy.signal.filtfilt), so Q is zero-phase and |Q| is the square of
the one-way filters' gains (designed by scipy.signal.butter and scipy.signal.iirnotch).

Design criterion (docs/method.md §6.4, the source's margin): for every measured posture l

    |Q(f) (1 - L(f) PS_l(f))| <= margin (0.5)     at every measured line f,

and above the measured band, where no PS_l is known, |Q(f)| (1 + |L(f)| |PS_bound(f)|)
<= margin, PS_bound the largest measured |PS_l| at the band's top falling as 1/f² (the
double integrator). :func:`design` finds the largest cut-off on a grid that meets it
without notches. Notched designs (at most ``max_notches``, widths from ``notch_widths_hz``,
narrowest first, placed greedily at the worst violation) are tried at every higher cut-off;
one wins only if its **pass band** (the width of the frequencies up to ``f_max_hz`` where
|Q| >= 0.5, i.e. where learning acts) is at least ``notch_gain_hz`` wider than the
un-notched design's: a higher cut-off whose notches remove as much as it adds is no gain.
Among the notched designs the widest pass band wins (ties: the higher cut-off; at each
cut-off the fewest and narrowest notches that meet the criterion). The result names the frequency and posture that limit the cut-off.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.signal

MARGIN = 0.5


class QDesignError(ValueError):
    pass


@dataclass
class QFilter:
    """Zero-phase Q: low-pass cutoff_hz of ``order``, notches [(f0_hz, width_hz), ...]."""

    cutoff_hz: float
    order: int = 4
    notches: list = field(default_factory=list)
    fs: float = 1000.0

    def sections(self) -> list[tuple[np.ndarray, np.ndarray]]:
        nyq = self.fs / 2
        if not 0 < self.cutoff_hz < nyq:
            raise QDesignError(f"cutoff_hz {self.cutoff_hz}: must be in (0, {nyq:g})")
        out = [scipy.signal.butter(self.order, self.cutoff_hz, fs=self.fs)]
        for f0, bw in self.notches:
            if not (0 < f0 < nyq and bw > 0):
                raise QDesignError(f"notch at {f0} Hz, width {bw} Hz: need 0 < f0 < {nyq:g}, width > 0")
            out.append(scipy.signal.iirnotch(f0, f0 / bw, fs=self.fs))
        return out

    def response(self, f_hz, cache: dict | None = None) -> np.ndarray:
        """|Q| at f_hz (real, zero phase). ``cache``: a dict for one f_hz, reused across
        filters that share sections (the automatic design tries thousands)."""
        f = np.atleast_1d(f_hz)
        g = np.ones(len(f))
        keys = [("lp", self.order, self.cutoff_hz)] + [("notch", f0, bw) for f0, bw in self.notches]
        secs = None
        for i, key in enumerate(keys):
            h = None if cache is None else cache.get(key)
            if h is None:
                secs = secs or self.sections()
                b, a = secs[i]
                h = np.abs(scipy.signal.freqz(b, a, worN=f, fs=self.fs)[1]) ** 2
                if cache is not None:
                    cache[key] = h
            g = g * h
        return g

    def apply(self, x) -> np.ndarray:
        """Q applied to x (n,) or (n, m) along axis 0, forward and backward."""
        y = np.asarray(x, dtype=float)
        for b, a in self.sections():
            y = scipy.signal.filtfilt(b, a, y, axis=0)
        return y

    def to_dict(self) -> dict:
        return {"cutoff_hz": float(self.cutoff_hz), "order": int(self.order),
                "notches": [[float(f0), float(bw)] for f0, bw in self.notches],
                "fs": float(self.fs)}

    @classmethod
    def from_dict(cls, d: dict, where: str = "Q") -> "QFilter":
        try:
            q = cls(float(d["cutoff_hz"]), int(d.get("order", 4)),
                    [(float(a), float(b)) for a, b in d.get("notches", [])],
                    float(d.get("fs", 1000.0)))
        except (KeyError, TypeError, ValueError) as ex:
            raise QDesignError(f"{where}: needs cutoff_hz, order, notches [[f0, width], ...]: {ex}") from None
        try:
            q.sections()
        except QDesignError as ex:
            raise QDesignError(f"{where}: {ex}") from None
        return q


@dataclass
class Criterion:
    """|Q (1 - L PS_l)| of every posture: worst value, where (frequency, posture index)."""

    worst: float
    at_hz: float
    posture: int | None          # None: above the measured band
    curves: np.ndarray           # (n_postures, nf) |Q (1 - L PS_l)| at the measured lines


def criterion(q: QFilter, f_hz, PS, L_resp, above_hz=None, L_above=None,
              ps_bound_top=None, caches=(None, None)) -> Criterion:
    """Evaluate the criterion (module doc). PS (n_postures, nf) at f_hz; L_resp = L(f_hz);
    above_hz: frequencies above the measured band (with L_above = L there and ps_bound_top
    = max |PS| at the top measured line)."""
    Qm = q.response(f_hz, caches[0])
    curves = np.abs(Qm[None, :] * (1 - L_resp[None, :] * PS))
    i = np.unravel_index(int(np.argmax(curves)), curves.shape)
    worst, at, post = float(curves[i]), float(f_hz[i[1]]), int(i[0])
    if above_hz is not None and len(above_hz):
        bound = ps_bound_top * (f_hz[-1] / above_hz) ** 2
        up = q.response(above_hz, caches[1]) * (1 + np.abs(L_above) * bound)
        j = int(np.argmax(up))
        if up[j] > worst:
            worst, at, post = float(up[j]), float(above_hz[j]), None
    return Criterion(worst, at, post, curves)


def pass_band_hz(q: QFilter, f_max_hz: float, step_hz: float = 0.1) -> float:
    """Width [Hz] of the frequencies in (0, f_max_hz] where |Q| >= 0.5 (learning acts)."""
    f = np.arange(step_hz, f_max_hz + 1e-9, step_hz)
    return float(np.count_nonzero(q.response(f) >= 0.5) * step_hz)


@dataclass
class Design:
    q: QFilter
    crit: Criterion
    no_notch: QFilter           # the best design without notches
    no_notch_crit: Criterion
    limit: dict                 # what stops the cut-off from rising further
    tried: int
    pass_band_hz: float = 0.0   # of q (pass_band_hz)
    no_notch_pass_band_hz: float = 0.0


def design(f_hz, PS, L_resp, margin: float = MARGIN, order: int = 4, f_min_hz: float = 2.0,
           f_max_hz: float = 150.0, step_hz: float = 0.5, max_notches: int = 2,
           notch_widths_hz=(2.0, 4.0, 8.0), notch_gain_hz: float = 3.0, fs: float = 1000.0,
           L_func=None) -> Design:
    """Automatic Q (module doc). PS (n_postures, nf) complex at f_hz (the measured lines);
    L_resp: L at f_hz; L_func(f) -> L at other frequencies (for the band above)."""
    f_hz = np.asarray(f_hz, float)
    PS = np.atleast_2d(np.asarray(PS, complex))
    if PS.shape[1] != f_hz.size or np.asarray(L_resp).shape != f_hz.shape:
        raise QDesignError(f"PS {PS.shape}, L {np.shape(L_resp)} and f_hz {f_hz.shape} disagree")
    above = np.arange(np.floor(f_hz[-1]) + 1, fs / 2, 1.0) if L_func is not None else None
    L_above = L_func(above) if above is not None else None
    ps_top = float(np.max(np.abs(PS[:, -1])))
    grid = np.arange(f_min_hz, min(f_max_hz, fs / 2 - 1) + 1e-9, step_hz)
    tried = 0
    caches = ({}, {})

    def ok(q):
        nonlocal tried
        tried += 1
        c = criterion(q, f_hz, PS, L_resp, above, L_above, ps_top, caches)
        return c.worst <= margin, c

    best0, fail0 = None, None
    for fc in grid[::-1]:
        good, c = ok(QFilter(float(fc), order, [], fs))
        if good:
            best0 = (QFilter(float(fc), order, [], fs), c)
            break
        fail0 = (float(fc), c)
    if best0 is None:
        c = fail0[1]
        err = QDesignError(f"no cut-off from {f_min_hz} Hz meets |Q(1 - L PS)| <= {margin}: at "
                           f"{grid[0]} Hz the worst is {c.worst:.3f} at {c.at_hz:g} Hz, posture "
                           f"{c.posture}")
        err.posture, err.at_hz, err.worst = c.posture, c.at_hz, c.worst
        raise err
    chosen, fail = best0, fail0
    f_top = float(grid[-1])
    w0 = pass_band_hz(best0[0], f_top)
    best_w = w0
    # notched designs: every cut-off above fc0 (from the top); the widest pass band wins
    fc0 = best0[0].cutoff_hz
    fail_n = None
    for fc in grid[::-1]:
        if fc <= fc0:
            break
        found, c = _with_notches(float(fc), order, fs, ok, max_notches, notch_widths_hz)
        if found is None:
            fail_n = (float(fc), c)
            continue
        w = pass_band_hz(found, f_top)
        if w >= w0 + notch_gain_hz and w > best_w + 1e-9:
            chosen, fail, best_w = (found, c), fail_n, w
    # what limits it: the criterion at the next cut-off up, as tried (None: top of the grid)
    limit = None if fail is None else {"next_cutoff_hz": fail[0], "worst": fail[1].worst,
                                       "at_hz": fail[1].at_hz, "posture": fail[1].posture}
    return Design(chosen[0], chosen[1], best0[0], best0[1], limit, tried, best_w, w0)


def _with_notches(fc, order, fs, ok, max_notches, widths):
    """Greedy: place a notch at the worst violation, narrowest width first that helps.
    Returns (QFilter, its criterion), or (None, the last criterion tried)."""
    notches = []
    good, c = ok(QFilter(fc, order, [], fs))
    for _ in range(max_notches):
        if good:
            return QFilter(fc, order, notches, fs), c
        if c.posture is None:     # violated above the measured band: a notch cannot help
            return None, c
        f0 = c.at_hz
        best = None
        for bw in widths:
            q = QFilter(fc, order, [*notches, (f0, bw)], fs)
            g, cc = ok(q)
            if g:
                return q, cc
            if best is None or cc.worst < best[1].worst:
                best = (bw, cc)
        if best[1].worst >= c.worst:   # no width improves it
            return None, c
        notches.append((f0, best[0]))
        good, c = ok(QFilter(fc, order, notches, fs))
    return (QFilter(fc, order, notches, fs), c) if good else (None, c)
