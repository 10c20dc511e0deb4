"""FRF measurement, nominal models and learning filters over the node graph (docs/frf.md,
issue #11 item 7).

Runs ``rrr-frf`` (load rod, PD, the 24 source postures, seed 0) into out/bench/frf/, then
``rrr-ilc-design`` and ``rrr-hinf-design --frf`` on it, and reports:

- the wall time of the whole FRF set (the machine's lock-step rate beside it: the figure
  depends on the machine, the FRFs do not);
- per joint: median coherence, the fit error of the nominal P⁰S (median relative, over
  the fit band), the automatic Q (cut-off, notches, pass band) and its worst
  |Q (1 − L PS_l)| over the measured postures (goal <= 0.5, the design margin), the largest
  cross coupling |PS_ji / PS_jj| in 10-30 Hz;
- per joint: the worst modulus margin of the H∞ and the PD loops on the measured FRFs.

The writing-task RMS of H∞ against PD is bench_graph's rows.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import time
from pathlib import Path

from bench import Row

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "bench" / "frf"


def rows() -> list[Row]:
    from rrr_bringup import hinf_design
    from rrr_ilc.cli import frf, ilc_design

    shutil.rmtree(OUT, ignore_errors=True)
    t0 = time.perf_counter()
    code = frf.main(["--postures", "source", "--out", str(OUT), "--seed", "0", "--quiet"])
    wall = time.perf_counter() - t0
    man = json.loads((OUT / "manifest.json").read_text()) if (OUT / "manifest.json").exists() else {}
    ok = sum(e["status"] == "ok" for e in man.get("experiments", []))
    rate = ""
    summ = [json.loads(p.read_text()) for p in OUT.glob("J*_P*/summary.json")]
    rates = [s.get("rate_hz") for s in summ if s.get("rate_hz")]
    if rates:
        rate = f", lock-step {min(rates):.0f}-{max(rates):.0f} samples/s"
    out = [Row("rrr-frf: 24 experiments (16 + 4 + 4 postures)", wall, "s wall", "",
               f"exit {code}, {ok} ok, load avg {os.getloadavg()[0]:.1f}{rate}")]
    if code != 0 or not (OUT / "report.json").exists():
        return out
    rep = json.loads((OUT / "report.json").read_text())
    with contextlib.redirect_stdout(io.StringIO()):
        dcode = ilc_design.main(["--frf", str(OUT)])
        hcode = hinf_design.main(["--frf", str(OUT), "--out", str(OUT / "hinf.yaml")])
    des = json.loads((OUT / "ilc_design" / "design.json").read_text()) if dcode == 0 else None
    hm = OUT / "hinf_measured" / "report.json"
    hres = json.loads(hm.read_text()) if hm.exists() else None
    for j in ("1", "2", "3"):
        r = rep["joints"].get(j)
        if r is None:
            continue
        out.append(Row(f"joint {j}: median coherence of PS_jj", r["median_coherence"], "",
                       ">= 0.95", f"{len(r['postures_deg'])} postures"))
        fps = r.get("fit_PS", {})
        if "median_rel_error" in fps:
            out.append(Row(f"joint {j}: fit of the nominal P⁰S, median relative error",
                           fps["median_rel_error"], "", "<= 0.2",
                           f"order {fps['order']}, 1-{r['fit_hz']:g} Hz"))
        band = next((c for c in r["cross_coupling"] if c["band_hz"] == [10.0, 30.0]), None)
        if band is not None:
            out.append(Row(f"joint {j}: largest cross coupling |PS_ji/PS_jj|, 10-30 Hz",
                           band["max_ratio"], "", "",
                           f"at {band['at_hz']:g} Hz on q{band['output_joint']}, posture "
                           f"{band['posture_deg']}"))
        if des is not None:
            d = des["joints"][j]
            notch = ", ".join(f"{a:g}/{b:g}" for a, b in d["Q"]["notches"]) or "none"
            out.append(Row(f"joint {j}: automatic Q cut-off", d["Q"]["cutoff_hz"], "Hz", "",
                           f"notches {notch}; pass band {d['pass_band_hz']:.1f} Hz; source "
                           f"final {ilc_design.SOURCE_Q['pd']['final'][int(j) - 1]:g} Hz"))
            out.append(Row(f"joint {j}: worst |Q (1 - L PS_l)| over the postures", d["worst"],
                           "", "<= 0.5", f"at {d['worst_at_hz']:g} Hz, {d['worst_posture_deg']}"))
        if hres is not None and j in hres["joints"]:
            hj = hres["joints"][j]
            wh, wp = hj["hinf"]["worst"], hj["pd"]["worst"]
            out.append(Row(f"joint {j}: measured loops, worst modulus margin H∞ / PD",
                           wh["modulus_margin"], "", "",
                           f"PD {wp['modulus_margin']:.3f}; shown stable H∞ {wh['stable']}/"
                           f"{wh['n']}, PD {wp['stable']}/{wp['n']} (exit {hcode})"))
    if des is None:
        out.append(Row("rrr-ilc-design", float("nan"), "", ">= 0", f"exit {dcode}"))
    return out
