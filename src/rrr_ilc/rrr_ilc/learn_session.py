"""A folder per learning session (docs/learning.md §2). ROS-free.

    folder/
      manifest.json    config, trials (number, status, RMS, gain, guard action), format
      trial_001/       trial 1's bag and summary (written by the trial runner)
      u_001.npy        the feedforward u_ilc trial 1 runs with (zeros), u_002.npy the next, ...
      e_001.npy        the error trial 1's update learnt from (n, 3) [rad], from its bag:
                       e = q_r − q, or the tip sensor's error in joint space (learn_from tip);
                       for a ``repeat`` trial (no learning): its e = q_r − q

Order of writing after trial k: e_k, then u_{k+1} (each atomically: a temporary file, then
os.replace), then the manifest marks trial k ``ok`` with its figures and the guard's
decision. So a kill at any moment leaves trial k either ``ok`` with u_{k+1} on disk, or not
``ok``: on resume such a trial (``pending``: cut short, or recorded but not learnt from) is
marked ``failed`` and never learnt from, and the next trial runs u_k again under a new
number (a trial number is never reused: its folder holds that trial's bag).
"""
from __future__ import annotations

import datetime
import json
import os
from pathlib import Path

import numpy as np

from rrr_ilc.session import SessionError, _differences, _plain, write_json_atomic

FORMAT = "ilc-1"
MANIFEST = "manifest.json"
STATUSES = ("pending", "ok", "failed", "repeat")


def _atomic_npy(path: Path, a: np.ndarray) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        np.save(f, np.asarray(a, dtype=float))
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class LearnSession:
    """One learning session's folder. ``config`` (JSON-able): stored for a new folder; an
    existing folder must have been started with an equal one (the first differing key is
    named)."""

    def __init__(self, folder, config: dict, n_samples: int):
        self.folder = Path(folder)
        self.path = self.folder / MANIFEST
        self.n = int(n_samples)
        new = _plain(config)
        if self.path.exists():
            try:
                self.manifest = json.loads(self.path.read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise SessionError(f"{self.path}: not a readable manifest ({exc})") from None
            if not isinstance(self.manifest, dict) or self.manifest.get("format") != FORMAT:
                raise SessionError(f"{self.path}: not a learning-session manifest ({FORMAT})")
            diff = _differences(self.manifest.get("config"), new)
            if diff:
                raise SessionError(f"{self.path}: the session was started with another config "
                                   f"(key '{diff[0]}' differs); use a new folder or the same "
                                   "options")
        else:
            self.folder.mkdir(parents=True, exist_ok=True)
            self.manifest = {"format": FORMAT, "created": datetime.datetime.now(
                datetime.timezone.utc).isoformat(timespec="seconds"), "config": new,
                "n_samples": self.n, "trials": []}
            _atomic_npy(self.u_path(1), np.zeros((self.n, 3)))
            self._write()

    # ---- files -----------------------------------------------------------------------------
    def u_path(self, k: int) -> Path:
        return self.folder / f"u_{k:03d}.npy"

    def e_path(self, k: int) -> Path:
        return self.folder / f"e_{k:03d}.npy"

    @property
    def trials(self) -> list[dict]:
        return self.manifest["trials"]

    def _write(self) -> None:
        write_json_atomic(self.path, self.manifest)

    def load_u(self, k: int) -> np.ndarray:
        try:
            u = np.load(self.u_path(k))
        except (OSError, ValueError) as exc:
            raise SessionError(f"{self.u_path(k)}: cannot read the feedforward ({exc})") from None
        if u.shape != (self.n, 3) or not np.all(np.isfinite(u)):
            raise SessionError(f"{self.u_path(k)}: shape {u.shape} or non-finite values; "
                               f"expected ({self.n}, 3) finite")
        return u

    # ---- trials ----------------------------------------------------------------------------
    def state(self) -> dict:
        """Where to go on: {"next": the next trial number, "u_from": the number of the u
        file it runs with, "gain": the gain, "ok": complete trials}. Trials not ``ok`` are
        marked ``failed`` first (module doc)."""
        changed = False
        for t in self.trials:
            if t["status"] == "pending":
                t["status"] = "failed"
                t["note"] = ("interrupted: cut short or not learnt from (found on resume); "
                             "never learnt from")
                changed = True
        if changed:
            self._write()
        ok = [t for t in self.trials if t["status"] == "ok"]
        nxt = max([t["k"] for t in self.trials], default=0) + 1
        if not ok:
            return {"next": nxt, "u_from": 1, "gain": None, "ok": []}
        last = ok[-1]
        return {"next": nxt, "u_from": last["u_next"], "gain": last["gain_next"], "ok": ok}

    def begin(self, k: int, u_from: int) -> None:
        """Trial k starts with u file ``u_from`` (listed as pending)."""
        self.trials.append({"k": int(k), "status": "pending", "u_file": self.u_path(u_from).name,
                            "u_from": int(u_from), "note": ""})
        self._write()

    def _entry(self, k: int) -> dict:
        for t in self.trials:
            if t["k"] == k:
                return t
        raise SessionError(f"{self.path}: no trial {k}")

    def fail(self, k: int, note: str) -> None:
        t = self._entry(k)
        t["status"], t["note"] = "failed", note
        self._write()

    def repeated(self, k: int, e: np.ndarray, figures: dict) -> None:
        """Trial k was a repeated trial without learning: its e = q_r − q is written, then
        the manifest marks it ``repeat``; the next trial runs the same u again."""
        _atomic_npy(self.e_path(k), e)
        t = self._entry(k)
        t.update(status="repeat", **_plain(figures))
        self._write()

    def complete(self, k: int, e: np.ndarray, u_next: np.ndarray | None, u_next_from: int,
                 gain_next: float, figures: dict) -> None:
        """Trial k learnt from: e_k and (if given) u_{k+1} are written, then the manifest
        marks it ok; the next trial runs u file ``u_next_from`` with ``gain_next``."""
        _atomic_npy(self.e_path(k), e)
        if u_next is not None:
            _atomic_npy(self.u_path(k + 1), u_next)
        t = self._entry(k)
        t.update(status="ok", u_next=int(u_next_from), gain_next=float(gain_next),
                 **_plain(figures))
        self._write()
