"""Trial analysis (SPEC §5 "Analysis"): error statistics, tables and plots. ROS-free.

Works on arrays (:func:`summarize`) or on a trial bag read with ``rosbags``
(:func:`load_bag` -> :class:`TrialData`). Definitions:

- joint error e = q_r − q per joint, as the controller published it on /e [rad];
- tip error = FK(q_r) − FK(q) in x, y, z [m] with ``rrr_kinematics.forward``, where
  q = q_r − e (exactly the joint angles the controller's e refers to);
- true tip error = FK(q_r) − tip_true, if the plant published /sim/tip_true (includes the
  link deflection the joint encoders cannot see);
- RMS = sqrt(mean(x²)) and max = max |x| over the recorded samples of the trial, per
  component; missing samples (an aborted trial) are left out, not zero-filled;
- saturation: samples in which the commanded /tau exceeded a motor limit (any joint), and
  per joint.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

Ts = 1e-3
JOINT_FIELDS = ("e1", "e2", "e3")
AXES = ("x", "y", "z")

# base topic names (without the namespace) and the columns kept from each
STREAMS = {
    "/e": ("e", 3),
    "/q_r": ("q_r9", 9),
    "/p_r": ("p_r10", 10),
    "/tau": ("tau_cmd", 3),
    "/controller/state": ("ctrl12", 12),
    "/homing_sensors": ("homing9", 9),
    "/sim/tip_true": ("tip_true", 3),
}
JOINT_STREAMS = {"/joint_states": "js", "/sim/joint_states_true": "js_true"}
EVENTS = ("/trial", "/schedule", "/homing/state", "/plant/status", "/trial/status")


def rms(x, axis=0) -> np.ndarray:
    """Root mean square over ``axis``, ignoring NaN (missing samples)."""
    x = np.asarray(x, dtype=float)
    return np.sqrt(np.nanmean(x * x, axis=axis))


def max_abs(x, axis=0) -> np.ndarray:
    """max |x| over ``axis``, ignoring NaN."""
    return np.nanmax(np.abs(np.asarray(x, dtype=float)), axis=axis)


def tip_error(q_r, q) -> np.ndarray:
    """FK(q_r) − FK(q), (N, 3) [m] (SPEC §1.2 via rrr_kinematics.forward)."""
    from rrr_kinematics.kinematics import forward

    q_r = np.asarray(q_r, dtype=float)
    q = np.asarray(q, dtype=float)
    out = np.full(q_r.shape, np.nan)
    ok = np.isfinite(q_r).all(axis=1) & np.isfinite(q).all(axis=1)
    if ok.any():
        out[ok] = forward(q_r[ok]) - forward(q[ok])
    return out


def _stats(x) -> dict:
    x = np.asarray(x, dtype=float)
    good = np.isfinite(x).all(axis=1)
    if not good.any():
        return {"rms": [math.nan] * x.shape[1], "max": [math.nan] * x.shape[1],
                "rms_norm": math.nan, "max_norm": math.nan}
    x = x[good]
    norm = np.linalg.norm(x, axis=1)
    return {"rms": rms(x).tolist(), "max": max_abs(x).tolist(),
            "rms_norm": float(rms(norm)), "max_norm": float(norm.max())}


def summarize(e, q_r, tip_true=None, tau_cmd=None, tau_max=None) -> dict:
    """Statistics of one trial from arrays (N, 3): joint and tip errors, saturation.

    ``e``: /e errors; ``q_r``: joint references of the same samples; ``tip_true``:
    measured true tip (optional); ``tau_cmd`` with ``tau_max`` (3,): saturation counts.
    """
    e = np.asarray(e, dtype=float).reshape(-1, 3)
    q_r = np.asarray(q_r, dtype=float).reshape(-1, 3)
    if e.shape != q_r.shape:
        raise ValueError(f"e has shape {e.shape}, q_r {q_r.shape}: expected the same (N, 3)")
    good = np.isfinite(e).all(axis=1)
    out = {"samples": int(good.sum()), "joint_error": _stats(e)}
    tip = tip_error(q_r, q_r - e)
    out["tip_error"] = _stats(tip)
    if tip_true is not None:
        tip_true = np.asarray(tip_true, dtype=float).reshape(-1, 3)
        from rrr_kinematics.kinematics import forward

        ok = np.isfinite(q_r).all(axis=1) & np.isfinite(tip_true).all(axis=1)
        err = np.full(q_r.shape, np.nan)
        if ok.any():
            err[ok] = forward(q_r[ok]) - tip_true[ok]
        out["tip_error_true"] = _stats(err)
    else:
        out["tip_error_true"] = None
    if tau_cmd is not None and tau_max is not None:
        tau_cmd = np.asarray(tau_cmd, dtype=float).reshape(-1, 3)
        over = np.abs(tau_cmd) > np.asarray(tau_max, dtype=float)
        out["saturation"] = {"samples": int(over.any(axis=1).sum()),
                             "per_joint": over.sum(axis=0).astype(int).tolist()}
    else:
        out["saturation"] = None
    return out


# --- reading a trial bag -----------------------------------------------------------------
@dataclass
class TrialData:
    """A trial's recorded arrays, row i = sample k0 + i (NaN where nothing was recorded)."""

    k0: int
    n: int
    arrays: dict = field(default_factory=dict)
    events: dict = field(default_factory=dict)      # base topic -> [(k, value)]
    counts: dict = field(default_factory=dict)      # base topic -> messages in the bag
    namespace: str = ""

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.n) * Ts

    def get(self, name: str):
        return self.arrays.get(name)

    @property
    def e(self):
        return self.arrays.get("e")

    @property
    def q_r(self):
        a = self.arrays.get("q_r9")
        return None if a is None else a[:, 0:3]

    @property
    def p_r(self):
        a = self.arrays.get("p_r10")
        return None if a is None else a[:, 0:3]

    @property
    def tau_cmd(self):
        return self.arrays.get("tau_cmd")

    @property
    def tip_true(self):
        return self.arrays.get("tip_true")

    seen: dict = field(default_factory=dict)        # base topic -> (n,) bool

    def recorded(self, base: str) -> int:
        """Distinct samples of ``base`` (e.g. "/e") inside the trial window."""
        s = self.seen.get(base)
        return 0 if s is None else int(s.sum())

    def missing(self, base: str) -> list[int]:
        """Sample indices k of the window that ``base`` lacks."""
        s = self.seen.get(base)
        return [] if s is None else (np.flatnonzero(~s) + self.k0).tolist()


def _namespace(topics) -> str:
    for t in topics:
        if t.endswith("/joint_states") and not t.endswith("/sim/joint_states_true"):
            return t[: -len("/joint_states")]
    for t in topics:
        if t.endswith("/e"):
            return t[:-2]
    return ""


def load_bag(path: str | Path, k0: int | None = None, n: int | None = None) -> TrialData:
    """Read a trial bag with rosbags into :class:`TrialData`.

    ``k0``/``n`` default to the bag's /trial message (else the span of the /e samples).
    """
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    raw: dict[str, list] = {}
    with Reader(path) as reader:
        ns = _namespace([c.topic for c in reader.connections])
        for conn, _t, data in reader.messages():
            base = conn.topic[len(ns):] if conn.topic.startswith(ns) else conn.topic
            raw.setdefault(base, []).append(ts.deserialize_cdr(data, conn.msgtype))
    counts = {b: len(v) for b, v in raw.items()}
    events: dict[str, list] = {}
    for b in EVENTS:
        for m in raw.get(b, []):
            if b in ("/plant/status", "/trial/status"):
                try:
                    val = json.loads(m.data)
                except ValueError:
                    val = {"raw": m.data}
                events.setdefault(b, []).append((val.get("k"), val))
            else:
                d = np.asarray(m.data, dtype=float)
                events.setdefault(b, []).append((int(d[0]) if d.size else None, d))
    if (k0 is None or n is None) and events.get("/trial"):
        d = events["/trial"][-1][1]
        k0 = int(d[1]) if k0 is None else k0
        n = int(d[2]) if n is None else n
    if k0 is None or n is None:
        ks = [int(m.data[0]) for m in raw.get("/e", [])]
        if not ks:
            raise ValueError(f"{path}: no /trial message and no /e samples: k0, n unknown")
        k0 = min(ks) if k0 is None else k0
        n = (max(ks) - k0 + 1) if n is None else n
    td = TrialData(k0=int(k0), n=int(n), events=events, counts=counts, namespace=ns)
    for base, (key, width) in STREAMS.items():
        msgs = raw.get(base)
        if not msgs:
            continue
        a = np.full((n, width), np.nan)
        seen = np.zeros(n, dtype=bool)
        for m in msgs:
            d = m.data
            i = int(d[0]) - k0
            if 0 <= i < n and len(d) == width + 1:
                a[i] = d[1:]
                seen[i] = True
        td.arrays[key] = a
        td.seen[base] = seen
    for base, key in JOINT_STREAMS.items():
        msgs = raw.get(base)
        if not msgs:
            continue
        q, qd, tau = (np.full((n, 3), np.nan) for _ in range(3))
        seen = np.zeros(n, dtype=bool)
        for m in msgs:
            i = m.header.stamp.sec * 1000 + m.header.stamp.nanosec // 1_000_000 - k0
            if 0 <= i < n:
                seen[i] = True
                q[i] = m.position
                if len(m.velocity) == 3:
                    qd[i] = m.velocity
                if len(m.effort) == 3:
                    tau[i] = m.effort
        td.arrays[key + "_q"], td.arrays[key + "_qd"], td.arrays[key + "_tau"] = q, qd, tau
        td.seen[base] = seen
    return td


def summarize_trial(td: TrialData, tau_max=None) -> dict:
    """:func:`summarize` of a loaded trial plus completeness per topic."""
    if td.e is None or td.q_r is None:
        missing = [b for b, k in (("/e", td.e), ("/q_r", td.q_r)) if k is None]
        raise ValueError(f"trial bag has no {' and no '.join(missing)} samples")
    if tau_max is None:
        from rrr_kinematics.description import load_description

        tau_max = load_description().tau_max
    s = summarize(td.e, td.q_r, td.tip_true, td.tau_cmd, tau_max)
    s["k0"], s["n"] = td.k0, td.n
    s["duration_s"] = td.n * Ts
    s["recorded"] = {b: td.recorded(b) for b in td.seen}
    s["missing"] = {b: td.missing(b)[:20] for b in td.seen if td.recorded(b) < td.n}
    s["complete"] = bool(td.seen) and not s["missing"]
    return s


# --- tables ----------------------------------------------------------------------------------
def _f(v, scale=1.0, digits=3) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else \
        f"{v * scale:.{digits}f}"


def trial_table(rows: list[dict]) -> str:
    """Markdown table, one row per trial summary: joint RMS/max [mrad], tip RMS/max [mm]."""
    head = ("trial", "status", "samples", "e RMS 1/2/3 [mrad]", "e max 1/2/3 [mrad]",
            "tip RMS x/y/z [mm]", "tip max x/y/z [mm]", "true tip RMS x/y/z [mm]",
            "saturated")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in rows:
        je, te, tt = s.get("joint_error") or {}, s.get("tip_error") or {}, s.get("tip_error_true")

        def tri(d, key, scale):
            v = (d or {}).get(key)
            return "/".join(_f(x, scale) for x in v) if v else "–"

        sat = s.get("saturation") or {}
        lines.append("| " + " | ".join((
            str(s.get("name", s.get("trial", ""))), str(s.get("status", "")),
            f"{s.get('samples', 0)}/{s.get('n', '?')}",
            tri(je, "rms", 1e3), tri(je, "max", 1e3), tri(te, "rms", 1e3), tri(te, "max", 1e3),
            tri(tt, "rms", 1e3), str(sat.get("samples", "–")))) + " |")
    return "\n".join(lines) + "\n"


def write_summary(folder: str | Path, summary: dict) -> list[Path]:
    """summary.json and summary.md (one-row table plus the details) in ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    pj = folder / "summary.json"
    pj.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    pm = folder / "summary.md"
    extra = [f"- {k}: {summary[k]}" for k in ("trajectory", "feedback", "status", "reason",
                                              "k0", "n", "duration_s", "wall_time_s",
                                              "rate_hz", "bag", "complete")
             if k in summary and summary[k] not in (None, "")]
    pm.write_text(f"# Trial {summary.get('name', '')}\n\n" + trial_table([summary]) + "\n"
                  + "\n".join(extra) + "\n")
    return [pj, pm]


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# --- plots -----------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_errors(series: dict[str, TrialData], path: str | Path, title: str = "") -> Path:
    """Joint errors (mrad) and tip errors (mm) against trial time, one line per trial."""
    plt = _plt()
    fig, axes = plt.subplots(3, 2, figsize=(12, 8), sharex=True)
    for label, td in series.items():
        t = td.t
        e = td.e
        tip = tip_error(td.q_r, td.q_r - e)
        for j in range(3):
            axes[j, 0].plot(t, e[:, j] * 1e3, lw=0.8, label=label)
            axes[j, 1].plot(t, tip[:, j] * 1e3, lw=0.8, label=label)
    for j in range(3):
        axes[j, 0].set_ylabel(f"e{j + 1} [mrad]")
        axes[j, 1].set_ylabel(f"tip error {AXES[j]} [mm]")
        for a in axes[j]:
            a.grid(True, alpha=0.3)
    axes[2, 0].set_xlabel("trial time [s]")
    axes[2, 1].set_xlabel("trial time [s]")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    fig.suptitle(title or "joint errors e = q_r − q and tip errors FK(q_r) − FK(q)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_tip_path(series: dict[str, TrialData], path: str | Path, title: str = "",
                  magnify: float = 50.0) -> Path:
    """Tip path in the writing plane (x–z): the reference and, per trial, the actual path
    FK(q) (left) and the error magnified ``magnify`` times around the reference (right)."""
    from rrr_kinematics.kinematics import forward

    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(13, 5))
    ref_drawn = False
    for label, td in series.items():
        q_r, e = td.q_r, td.e
        ok = np.isfinite(q_r).all(axis=1) & np.isfinite(e).all(axis=1)
        p_ref = forward(q_r[ok])
        p_act = forward(q_r[ok] - e[ok])
        if not ref_drawn:
            for a in axes:
                a.plot(p_ref[:, 0], p_ref[:, 2], "k-", lw=1.0, label="reference FK(q_r)")
            ref_drawn = True
        axes[0].plot(p_act[:, 0], p_act[:, 2], lw=0.8, label=f"{label}: FK(q)")
        mag = p_ref + magnify * (p_act - p_ref)
        axes[1].plot(mag[:, 0], mag[:, 2], lw=0.8, label=f"{label}: error ×{magnify:g}")
        if td.tip_true is not None:
            tt = td.tip_true[ok]
            if np.isfinite(tt).all():
                magt = p_ref + magnify * (tt - p_ref)
                axes[1].plot(magt[:, 0], magt[:, 2], lw=0.6, ls=":",
                             label=f"{label}: true tip error ×{magnify:g}")
    for a, name in zip(axes, ("tip path", f"tip error magnified ×{magnify:g}")):
        a.set_xlabel("x [m]")
        a.set_ylabel("z [m]")
        a.set_aspect("equal", adjustable="datalim")
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8, loc="best")
        a.set_title(name)
    fig.suptitle(title or "tip path in the writing plane (x–z)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def analyse_folder(folder: str | Path, bag: str | Path | None = None, meta: dict | None = None,
                   plots: bool = True) -> dict:
    """Load ``folder``/bag, write summary.json/.md and the two plots; return the summary."""
    folder = Path(folder)
    bag = Path(bag) if bag is not None else folder / "bag"
    meta = dict(meta or {})
    td = load_bag(bag, meta.get("k0"), meta.get("n"))
    s = {**meta, **summarize_trial(td)}
    s["bag"] = str(bag)
    files = []
    if plots and s["samples"] > 0:
        name = s.get("name", folder.name)
        files.append(plot_errors({name: td}, folder / "errors.png", f"{name}: errors"))
        files.append(plot_tip_path({name: td}, folder / "tip_path.png", f"{name}: tip path"))
    s["plots"] = [str(f) for f in files]
    write_summary(folder, s)
    return s


def main(argv=None) -> int:
    """``python -m rrr_bringup.analysis <trial folder or bag> ...``: (re)write the summaries."""
    import argparse

    ap = argparse.ArgumentParser(description="Summarise trial bags (summary.json/.md, plots).")
    ap.add_argument("paths", nargs="+", help="trial folders (with bag/) or bag folders")
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    for p in map(Path, args.paths):
        folder, bag = (p.parent, p) if (p / "metadata.yaml").exists() else (p, p / "bag")
        meta = {}
        if (folder / "summary.json").exists():
            old = json.loads((folder / "summary.json").read_text())
            meta = {k: old[k] for k in ("name", "trial", "trajectory", "feedback", "status",
                                        "reason", "wall_time_s", "rate_hz") if k in old}
        rows.append(analyse_folder(folder, bag, meta, plots=not args.no_plots))
    print(trial_table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())


def compare_table(summaries: dict[str, dict]) -> str:
    """Markdown table comparing trials (columns) metric by metric (rows): joint error RMS
    and max per joint [mrad], tip error RMS and max in x, y, z [mm] (and the true tip RMS
    if recorded), saturated samples; with two trials also the ratio first/second."""
    labels = list(summaries)
    rows = []
    for key, what, unit, scale, names in (
            ("joint_error", "rms", "mrad", 1e3, ("e1", "e2", "e3")),
            ("joint_error", "max", "mrad", 1e3, ("e1", "e2", "e3")),
            ("tip_error", "rms", "mm", 1e3, AXES),
            ("tip_error", "max", "mm", 1e3, AXES),
            ("tip_error_true", "rms", "mm", 1e3, AXES)):
        for i, nm in enumerate(names):
            vals = []
            for lb in labels:
                d = summaries[lb].get(key) or {}
                v = d.get(what)
                vals.append(v[i] * scale if v else math.nan)
            if all(math.isnan(v) for v in vals):
                continue
            label = {"joint_error": "joint", "tip_error": "tip", "tip_error_true": "true tip"}[key]
            rows.append((f"{label} {nm} {what.upper() if what == 'rms' else what} [{unit}]", vals))
    sat = [(summaries[lb].get("saturation") or {}).get("samples", math.nan) for lb in labels]
    rows.append(("saturated samples", [float(v) for v in sat]))
    two = len(labels) == 2
    head = ["metric", *labels] + ([f"{labels[0]}/{labels[1]}"] if two else [])
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, vals in rows:
        cells = [name] + [("–" if math.isnan(v) else (f"{v:.0f}" if name.startswith("sat")
                                                       else f"{v:.3f}")) for v in vals]
        if two:
            a, b = vals
            cells.append("–" if (math.isnan(a) or math.isnan(b) or b == 0) else f"{a / b:.2f}")
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"
